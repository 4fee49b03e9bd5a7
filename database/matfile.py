"""Reading MATLAB .mat files (v5 through v7; v7.3 HDF5 files are refused with a clear message)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from synergrasp.errors import FormatError


def load_mat(path: str | Path) -> dict[str, np.ndarray]:
    """The variables of a .mat file (MATLAB's own ``__header__`` entries dropped)."""
    import scipy.io

    path = Path(path)
    try:
        with open(path, "rb") as fh:
            header = fh.read(128)
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if header.startswith((b"MATLAB 7.3", b"\x89HDF")):
        raise FormatError(f"{path}: a MATLAB v7.3 (HDF5) file; re-save it in MATLAB with save(..., '-v7')")
    try:
        data = scipy.io.loadmat(str(path))
    except NotImplementedError:
        raise FormatError(f"{path}: a MATLAB v7.3 (HDF5) file; re-save it in MATLAB with save(..., '-v7')") from None
    except Exception as exc:  # scipy raises several types for damaged files
        raise FormatError(f"{path}: not a readable .mat file ({type(exc).__name__}: {exc})") from None
    return {k: v for k, v in data.items() if not k.startswith("__")}


def only_variable(path: str | Path, data: dict[str, np.ndarray], names: tuple[str, ...] = ()) -> np.ndarray:
    """The variable called one of ``names`` or, when the file holds exactly one, that one."""
    for name in names:
        if name in data:
            return data[name]
    if len(data) == 1:
        return next(iter(data.values()))
    raise FormatError(f"{path}: expected a variable named {' or '.join(names)}; the file has {', '.join(data) or 'none'}")
