"""Environment maps: files, layouts, rotation, filtered resampling into layouts and the fisheye domain.

An environment map is an array ``(H, W, 3)`` of linear RGB radiance arriving from world direction ``d``,
row 0 at the top, in one of the layouts of :mod:`.layouts` (conventions: ``docs/environment-maps.md``).

>>> from dualstage.processing import envmap
>>> image, layout = envmap.load_envmap("builtin:white", size=16)
>>> image.shape, layout
((16, 32, 3), 'latlong')
"""

from ..tonemap import srgb_decode as srgb_to_linear
from ..tonemap import srgb_encode as linear_to_srgb
from .builtin import LoadedEnvmap, builtin_envmap, builtin_names, disc_coverage, load_envmap, parse_builtin
from .domains import Domain, fisheye_domain, layout_domain
from .io import read_alpha, read_envmap, write_envmap
from .layouts import (
    ANGULAR,
    CUBE,
    CUBE_VERTICAL,
    LATLONG,
    LAYOUTS,
    MIRRORBALL,
    direction_map,
    direction_to_pixel,
    infer_layout,
    layout_shape,
    layout_size,
    pixel_to_direction,
    solid_angle_density,
    solid_angle_map,
    valid_mask,
)
from .resample import envmap_to_fisheye, matching_size, resample, resample_to_domain, rotate_envmap

__all__ = [
    "ANGULAR",
    "CUBE",
    "CUBE_VERTICAL",
    "LATLONG",
    "LAYOUTS",
    "MIRRORBALL",
    "Domain",
    "LoadedEnvmap",
    "builtin_envmap",
    "builtin_names",
    "direction_map",
    "direction_to_pixel",
    "disc_coverage",
    "envmap_to_fisheye",
    "fisheye_domain",
    "infer_layout",
    "layout_domain",
    "layout_shape",
    "layout_size",
    "linear_to_srgb",
    "load_envmap",
    "matching_size",
    "parse_builtin",
    "pixel_to_direction",
    "read_alpha",
    "read_envmap",
    "resample",
    "resample_to_domain",
    "rotate_envmap",
    "solid_angle_density",
    "solid_angle_map",
    "srgb_to_linear",
    "valid_mask",
    "write_envmap",
]
