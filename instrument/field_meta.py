"""What identifies a processed field and which of its texels it measured: shared by what is derived from it.

``field_fingerprint`` lets a derived group (``preview/``, ``spots/``) tell whether it was made from the
field there now; ``measured_image_mask`` is the fisheye image of the texels the field measured.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import zarr
from numpy.typing import NDArray

from dualstage.processing.errors import InputError

from .dataset import Dataset
from .dataset_info import missing_field_error
from .field_kernel import FieldKernel, FieldRecipe, field_array


def field_fingerprint(dataset: Dataset) -> str:
    """A digest of ``field/``'s attributes, the reflectance array's metadata and its chunk files' sizes:
    it changes whenever ``process`` writes the field again (the attributes hold the time), and copying
    the dataset keeps it. Cheap: nothing is decompressed."""
    root = zarr.open_group(os.fspath(dataset.path), mode="r")
    field = root.get("field")
    array = field.get("reflectance") if isinstance(field, zarr.Group) else None
    if not isinstance(field, zarr.Group) or not isinstance(array, zarr.Array):
        raise missing_field_error(dataset)
    digest = hashlib.blake2b(digest_size=16)
    digest.update(json.dumps(field.attrs.asdict(), sort_keys=True, default=str).encode())
    digest.update(json.dumps([list(array.shape), str(array.dtype), list(array.chunks)]).encode())
    folder = dataset.path / "field" / "reflectance"
    sizes = []
    for directory, _, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(FileNotFoundError):
                item = Path(directory) / name
                sizes.append((item.relative_to(folder).as_posix(), item.stat().st_size))
    digest.update(json.dumps(sorted(sizes)).encode())
    return digest.hexdigest()


def measured_image_mask(dataset: Dataset) -> NDArray[np.bool_]:
    """(H, W): the fisheye pixels whose reflectance the field measured (wall only, not hidden)."""
    root = zarr.open_group(os.fspath(dataset.path), mode="r")
    calibration = root["field"].attrs.get("calibration")
    if not isinstance(calibration, dict):
        raise InputError(f"{dataset.path}: field: the calibration it was made with is missing")
    kernel = FieldKernel(FieldRecipe.from_dataset(calibration, dataset.plan))
    texels = np.asarray(field_array(os.fspath(dataset.path), "texels")[:])
    mask = np.zeros(kernel.valid.shape, dtype=bool)
    mask[texels[:, 0], texels[:, 1]] = kernel.measured
    return mask
