"""tspvol: fast volume rendering of time-varying fields with a time-space partitioning tree.

>>> import tspvol
>>> data = tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=4)
>>> tree = tspvol.build(data, brick=16, metric="cov", progress=False)
>>> frame = tspvol.Renderer(tree, 64, 64).render(2, spatial_tol=0.0, temporal_tol=0.01)
>>> frame.image.shape
(64, 64, 4)
"""

from . import datasets, errors, quality, readers
from .camera import Camera
from .render import DEFAULT_MEMORY_BUDGET, Frame, Renderer
from .settings import RenderSettings
from .transfer import TransferFunction
from .tree import Tree, build, open

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "DEFAULT_MEMORY_BUDGET",
    "Frame",
    "RenderSettings",
    "Renderer",
    "TransferFunction",
    "Tree",
    "build",
    "datasets",
    "errors",
    "open",
    "quality",
    "readers",
]
