"""Database: the grasp database (SQLite), ingest, import of external data, PCA synergies."""
