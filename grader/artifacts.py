"""Readers for what a worker or a script wrote, as untrusted data (the trusted side's only readers).

A file a submission wrote is read as bytes first (kit.read_output: no link followed, a size cap),
then parsed here, where everything that could make the parser reach beyond those bytes or
allocate without bound is refused before any value is used: HDF5 soft and external links,
external storage, virtual datasets, filters other than HDF5's built-in ones, non-numeric dtypes,
and declared shapes over a cap. A .keras file is a zip: its members are checked, its weights file
goes through the same HDF5 checks, and it is loaded in Keras's safe mode from a file of the
grader's own. (Keras 3's saving_lib refuses links and external storage too; these checks hold for
every Keras version the kit supports.)
"""
from __future__ import annotations

import io
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

MAX_ELEMENTS = 64 * 2**20           # of one dataset
BUILTIN_FILTERS = {1, 2, 3}         # deflate, shuffle, fletcher32 (what h5py writes itself)
KERAS_MEMBERS = {"metadata.json", "config.json", "model.weights.h5", "assets"}


class UnsafeArtifact(ValueError):
    """A file the submission wrote holds something the grader refuses to read."""


def _check_dataset(name: str, dset, max_elements: int) -> None:
    if dset.dtype.kind not in "fiub" or dset.dtype.fields is not None or dset.dtype.subdtype is not None:
        raise UnsafeArtifact(f"{name} has the data type {dset.dtype}, not a plain number type")
    if dset.external:
        raise UnsafeArtifact(f"{name} keeps its data in another file (HDF5 external storage)")
    if dset.is_virtual:
        raise UnsafeArtifact(f"{name} is a virtual dataset (its data lies in other files)")
    plist = dset.id.get_create_plist()
    filters = {plist.get_filter(i)[0] for i in range(plist.get_nfilters())}
    if filters - BUILTIN_FILTERS:
        raise UnsafeArtifact(f"{name} is stored with a filter plugin ({sorted(filters - BUILTIN_FILTERS)})")
    size = int(np.prod(dset.shape, dtype=np.float64)) if dset.shape is not None else 0
    if size > max_elements:
        raise UnsafeArtifact(f"{name} declares {size} values (at most {max_elements} expected)")


def _walk(group, prefix: str, out: dict, max_elements: int, read: bool) -> None:
    import h5py
    for key in group.keys():
        name = f"{prefix}/{key}"
        link = group.get(key, getlink=True)
        if not isinstance(link, h5py.HardLink):
            raise UnsafeArtifact(f"{name} is a {type(link).__name__} (links are not read)")
        kind = group.get(key, getclass=True)
        if kind is h5py.Group:
            _walk(group[key], name, out, max_elements, read)
        elif kind is h5py.Dataset:
            dset = group[key]
            _check_dataset(name, dset, max_elements)
            if read:
                out[name.lstrip("/")] = np.asarray(dset[()])
        else:
            raise UnsafeArtifact(f"{name} is an HDF5 {getattr(kind, '__name__', kind)}, not a group or dataset")


def h5_arrays(data: bytes, max_elements: int = MAX_ELEMENTS, read: bool = True) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file given as bytes: {'vars/0': array, ...}, after the checks
    above (UnsafeArtifact says what was refused; OSError: not an HDF5 file)."""
    import h5py
    out: dict = {}
    with h5py.File(io.BytesIO(data), "r") as f:
        _walk(f, "", out, max_elements, read)
    return out


def check_keras(data: bytes) -> None:
    """A .keras file's bytes: a zip of Keras's own members whose weights pass h5_arrays' checks."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise UnsafeArtifact(f"not a .keras file (a zip): {exc}") from None
    with archive:
        for m in archive.infolist():
            top = m.filename.split("/")[0]
            if top not in KERAS_MEMBERS or ".." in m.filename.split("/") or m.filename.startswith("/"):
                raise UnsafeArtifact(f"it holds {m.filename!r}, which Keras does not write")
            if (m.external_attr >> 16) & 0o170000 == 0o120000:
                raise UnsafeArtifact(f"it holds a link ({m.filename!r})")
        if "model.weights.h5" in archive.namelist():
            h5_arrays(archive.read("model.weights.h5"), read=False)


def load_keras(data: bytes, folder=None):
    """The model in a .keras file's bytes, checked (check_keras) and loaded in safe mode from a
    file of the grader's own (in `folder`, else a temporary one)."""
    import keras
    check_keras(data)
    where = Path(tempfile.mkdtemp(prefix="kit-model-", dir=folder))
    try:
        path = where / "trained.keras"
        path.write_bytes(data)
        # compiled as saved (classify.py may evaluate it); safe mode deserializes no code
        return keras.models.load_model(path, safe_mode=True)
    finally:
        shutil.rmtree(where, ignore_errors=True)   # the model is in memory once loaded
