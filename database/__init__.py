"""Database: the grasp database (SQLite), ingest, import of external data, PCA synergies.

What a user imports::

    from synergrasp.database import GraspDatabase, ingest, fit_synergies
"""

from synergrasp.database.export import export_database
from synergrasp.database.glove import GloveSettings, import_glove, read_glove_csv, read_west_hogan
from synergrasp.database.ingest import IngestReport, IngestSettings, ingest
from synergrasp.database.pca import SynergyFit, SynergySettings, extract_synergies, fit_synergies
from synergrasp.database.published import import_synergies, read_graspit_xml, read_syngrasp, write_graspit_xml
from synergrasp.database.store import GraspDatabase

__all__ = ["GloveSettings", "GraspDatabase", "IngestReport", "IngestSettings", "SynergyFit", "SynergySettings",
           "export_database", "extract_synergies", "fit_synergies", "import_glove", "import_synergies", "ingest", "read_glove_csv",
           "read_graspit_xml", "read_syngrasp", "read_west_hogan", "write_graspit_xml"]
