"""aobench's core: the plant, calibration, runner, store, reports and tools.

``import suite`` registers the gymnasium ids (``suite.gym_registration``);
``suite.__version__`` is the installed distribution's version.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("aobench")
except _metadata.PackageNotFoundError:  # a source tree on sys.path without an install
    __version__ = "0+unknown"

from .gym_registration import register as _register  # noqa: E402

_register()
