"""Runs inside Blender: fixes for two bugs of Debian's Blender 3.4.1 (bookworm), whose
bundled importers predate the Python and NumPy it runs on. Only these two calls change;
the importers are Blender's own otherwise."""

import builtins

import io_anim_bvh.import_bvh
import numpy


def open_without_u(file, mode="r", *args, **kwargs):
    """open() for the BVH importer, which opens files in mode 'rU', a mode Python 3.11 no
    longer accepts ('r' reads the same)."""
    return builtins.open(file, mode.replace("U", ""), *args, **kwargs)


def patch_importers() -> None:
    """The BVH importer gets :func:`open_without_u`; the glTF importer's
    ``dtype=np.bool`` (an alias NumPy 1.24 removed; it meant the builtin) works again."""
    io_anim_bvh.import_bvh.open = open_without_u
    if "bool" not in numpy.__dict__:
        numpy.bool = bool
