"""Reading NPZ archives whole, with one package error for every way a file can be unreadable."""

from __future__ import annotations

import pickle
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from softprio.errors import SoftprioError

#: What numpy and zipfile raise on a missing, truncated, garbage or pickled file.
UNREADABLE = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, pickle.UnpicklingError, KeyError)


def read_npz(path: str | Path, where: str, error: type[SoftprioError]) -> dict[str, NDArray[np.generic]]:
    """Every array of the NPZ archive at ``path``, read now (numpy reads lazily, so a truncated archive would fail
    later); ``error`` naming ``where`` if the file is not a readable archive without pickled objects."""
    try:
        archive = np.load(path, allow_pickle=False)
    except UNREADABLE as exc:
        raise error(f"{where} is not a readable NPZ archive: {type(exc).__name__}: {exc}") from None
    if not hasattr(archive, "files"):
        raise error(f"{where} holds a single array (.npy); expected an NPZ archive of named arrays")
    try:
        with archive:
            return {key: np.asarray(archive[key]) for key in archive.files}
    except UNREADABLE as exc:
        raise error(f"{where} is not a readable NPZ archive (truncated, corrupt, or holding pickled objects): "
                    f"{type(exc).__name__}: {exc}") from None
