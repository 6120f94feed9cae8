"""Reading and writing images and camera files: the boundary of hbao-ref.

Everything the core does not understand is converted here, once, into the
conventions of ``docs/conventions.md`` (linear eye depth ``d = -Z > 0`` with
background ``+inf``; unit OpenGL eye-space normals facing the camera;
``(row, col)`` images, row 0 at the top). The file formats, the channel
discovery rules, the depth and normal encodings and the camera-file schema are
documented in ``docs/io.md``.

The package (laid out as ``skimage.io``):

* :mod:`._files`: input checks, format sniffing, size limits, JSON files;
* :mod:`._outputs`: the output transaction: every output of a run validated, written to
  temporaries and renamed into place together (all or nothing);
* :mod:`.exr`: OpenEXR reading and writing, channel discovery;
* :mod:`.specs`: ``FILE:CHANNEL`` input specs;
* :mod:`.channels`: float64 stages as three float32 channels, and the channel names of a stage;
* :mod:`.encodings`: depth and normal conversions, pure arrays in and out;
* :mod:`.images`: depth / normal / compared images read and converted, AO and PNG written;
* :mod:`.camera_file`: camera JSON files.

Every public name is re-exported here: ``from hbao_ref.io import read_depth``.

* EXR goes through the official ``OpenEXR`` bindings (``OpenEXR.File``), all
  parts of multipart files included; never through imageio, which without its
  FreeImage binary silently writes a TIFF named ``.exr``.
* PNG and TIFF go through imageio's pillow plugin.
* Every failure caused by a file or a parameter raises :class:`InputError`
  (a ``ValueError``) whose message names the file and the channel or the
  parameter.
* Every write is atomic, and the outputs of one run are all or nothing
  (:func:`output_transaction`, ``docs/stability.md``): the data go to
  temporaries in the destinations' directories, which are renamed into place
  only when every output has been written; on any failure or interruption the
  temporaries are removed and existing outputs are left untouched. No output
  may be an input, another output or a non-regular file.
"""

from ._files import BYTES_PER_PIXEL, JSON_MAX_DIGITS, MAX_PIXELS, InputError, read_json  # noqa: F401  (BYTES_PER_PIXEL, MAX_PIXELS: the limits, read as hbao_ref.io.X)
from ._outputs import (NAME_MAX, TMP_PREFIX, OutputTransaction, Terminated, atomic_write, host_identity,
                       output_transaction, sweep_stale)
from .camera_file import CameraFile, load_camera, save_camera
from .encodings import (
    BLENDER_BACKGROUND,
    DEPTH_ENCODINGS,
    NORMAL_ENCODINGS,
    depth_to_linear,
    linear_to_depth,
    normals_from_eye,
    normals_to_eye,
    orient_normals,
)
from .exr import exr_names_quiet, find_depth_channel, find_normal_channels, read_exr, write_exr
from .specs import parse_spec
from .images import load_image, read_depth, read_image, read_normals, write_ao_exr, write_png

# The names under which hbao_ref.cli and hbao_ref._batch_manifest import these two (kept until they
# import the public names, ``atomic_write`` and ``exr_names_quiet``).
_atomic_write = atomic_write
_exr_names_quiet = exr_names_quiet

__all__ = [
    "InputError",
    "CameraFile",
    "DEPTH_ENCODINGS",
    "NORMAL_ENCODINGS",
    "BLENDER_BACKGROUND",
    "parse_spec",
    "read_exr",
    "write_exr",
    "read_image",
    "find_depth_channel",
    "find_normal_channels",
    "depth_to_linear",
    "linear_to_depth",
    "normals_to_eye",
    "normals_from_eye",
    "orient_normals",
    "read_depth",
    "read_normals",
    "write_ao_exr",
    "write_png",
    "load_camera",
    "save_camera",
    "load_image",
    "read_json",
    "output_transaction",
    "OutputTransaction",
    "Terminated",
    "sweep_stale",
    "host_identity",
    "TMP_PREFIX",
    "NAME_MAX",
    "JSON_MAX_DIGITS",
]
