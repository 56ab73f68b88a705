"""The defaults that the API, the command line, the viewer and the benchmarks share, written once."""

from . import _core

DEFAULT_WIDTH = 512
DEFAULT_HEIGHT = 512
#: The orbit camera a frame gets when it names none.
DEFAULT_AZIMUTH = 30.0
DEFAULT_ELEVATION = 20.0
DEFAULT_ZOOM = 1.0
#: Sample step along rays.
DEFAULT_STEP = 0.5
#: Accumulated opacity at which a ray stops.
DEFAULT_TERMINATION: float = _core.DEFAULT_TERMINATION
DEFAULT_BACKGROUND = (0.0, 0.0, 0.0)
DEFAULT_COLORMAP = "viridis"
