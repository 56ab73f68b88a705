"""The ``tspvol`` command line: ``demo``, ``build``, ``info``, ``render``, ``animate``, ``serve`` and
``verify``.

Every error a user can cause (a bad option, an unknown data set, a step out of range, a bad
transfer function) is a ``tspvol.errors`` error and ends as one line on stderr, ``error: ...``,
and exit code 2. Any other exception is a bug in tspvol and shows as one, with its traceback.

The options the commands share are written once, in groups (:class:`InputOptions`,
:class:`ViewOptions`, :class:`ToleranceOptions`, :class:`RendererOptions`); a command names
the groups it takes as parameters and receives one value per group.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
import re
import sys
import time
import traceback
import typing
import warnings
from contextlib import nullcontext
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Optional

import typer
from typer.core import TyperGroup

try:  # newer typer vendors click; older releases depend on click itself
    from typer._click import exceptions as _click_errors
except ImportError:  # pragma: no cover
    from click import exceptions as _click_errors

from . import __version__
from ._defaults import (
    DEFAULT_AZIMUTH,
    DEFAULT_COLORMAP,
    DEFAULT_ELEVATION,
    DEFAULT_HEIGHT,
    DEFAULT_STEP,
    DEFAULT_WIDTH,
    DEFAULT_ZOOM,
)
from .errors import ParameterError, StepOutOfRangeError, TspvolError
from .inputs import describe_inputs, load_input

__all__ = ["app", "main", "parse_pairs", "parse_numbers"]

EXIT_BAD_INPUT = 2
EXIT_BUG = 1
UsageError = _click_errors.UsageError
# Raised for a bare `tspvol` by click >= 8.2; older click prints the help itself.
_NO_ARGS_IS_HELP = tuple(filter(None, [getattr(_click_errors, "NoArgsIsHelpError", None)]))


# ----------------------------------------------------------------------------- error handling
def _one_line(text: str) -> str:
    return " ".join(str(text).split())


#: How the API names a setting in its messages, and the option a command-line user wrote.
_CLI_WORDS = [
    (r"\brenderer step\b", "--step"),
    (r"\bimage size: width\b", "--width"),
    (r"\bimage size: height\b", "--height"),
    (r"\bcamera zoom\b", "--zoom"),
    (r"\bcamera: fov\b", "--fov"),
    (r"\bcamera fov\b", "--fov"),
    (r"\btransfer function: range\b", "--range"),
    (r"\btransfer function: opacity\b", "--opacity"),
    (r"\btransfer function: a log scale\b", "--scale log"),
    (r"\bspatial_tol\b", "--spatial-tol"),
    (r"\btemporal_tol\b", "--temporal-tol"),
    (r"\btarget_psnr\b", "--psnr"),
    (r"\btarget_ms\b", "--ms"),
    (r"\bmemory_budget\b", "--memory-budget"),
    (r"^brick\b", "--brick"),
    (r"^metric\b", "--metric"),
    (r"\bvar=", "--var "),
    (r"\btime_dim=", "--time-dim "),
    (r"\bshape=", "--shape "),
    (r"\bdtype=", "--dtype "),
]


def _cli_words(message: str) -> str:
    """An API error message in the words of the command line."""
    for pattern, option in _CLI_WORDS:
        message = re.sub(pattern, option, message)
    return message


def _fail(message: str) -> int:
    sys.stderr.write(f"error: {_one_line(message)}\n")
    sys.stderr.flush()
    return EXIT_BAD_INPUT


def _warn_line(message, category, filename, lineno, file=None, line=None) -> None:
    sys.stderr.write(f"warning: {_one_line(message)}\n")


class _OneLineErrors(TyperGroup):
    """The command group, turning every user error into one ``error:`` line and exit code 2.

    Done in ``main`` rather than in each command so that option parsing errors (raised by the
    parser before any command runs) get the same treatment as errors from tspvol itself."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _warn_line
            code = self._run(args, prog_name, complete_var, **extra)
        code = code if isinstance(code, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code

    def _run(self, args, prog_name, complete_var, **extra):
        try:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _NO_ARGS_IS_HELP as exc:
            sys.stdout.write(exc.format_message())
            return EXIT_BAD_INPUT
        except UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "tspvol"
            return _fail(f"{exc.format_message()} (see '{where} --help')")
        except TspvolError as exc:
            return _fail(_cli_words(str(exc)))
        except OSError as exc:  # the system refused a file the user named (permissions, a full disk)
            return _fail(f"{exc.strerror or exc}: {exc.filename}" if exc.filename else str(exc))
        except (typer.Abort, KeyboardInterrupt):
            return _fail("interrupted")
        except Exception:  # noqa: BLE001 - anything else is a bug, and is shown as one
            traceback.print_exc()
            sys.stderr.write(f"tspvol {__version__}: this is a bug in tspvol, not a problem with the input; "
                             "please report it with the command and the traceback above\n")
            return EXIT_BUG


app = typer.Typer(
    cls=_OneLineErrors,
    name="tspvol",
    help="Fast volume rendering of time-varying fields with a time-space partitioning (TSP) tree.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,  # plain help, rewrapped to the terminal
    pretty_exceptions_show_locals=False,  # locals hold whole volumes
    context_settings={"help_option_names": ["-h", "--help"]},
)


def main(argv: list[str] | None = None) -> None:
    """The console script ``tspvol``."""
    app(args=argv, prog_name="tspvol")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"tspvol {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """Fast volume rendering of time-varying fields with a time-space partitioning (TSP) tree."""


# ----------------------------------------------------------------------------- option parsing
def parse_numbers(text: str, count: int, option: str, example: str) -> tuple[float, ...]:
    """``count`` comma-separated numbers, e.g. ``"0.1,0.2,0.3"``."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise typer.BadParameter(f"expected {count} comma-separated numbers such as {example!r}, got {text!r}",
                                 param_hint=option)
    return values


def parse_pairs(text: str, option: str, example: str) -> list[tuple[float, float]]:
    """Comma-separated ``a:b`` pairs of numbers, e.g. ``"1:0,3.8:0.03"``."""
    pairs = []
    for part in text.split(","):
        a, colon, b = part.partition(":")
        try:
            pair = (float(a), float(b)) if colon else None
        except ValueError:
            pair = None
        if pair is None:
            raise typer.BadParameter(f"expected pairs a:b separated by commas such as {example!r}, got {part.strip()!r}",
                                     param_hint=option)
        pairs.append(pair)
    return pairs


def _show_progress(option: Optional[bool]) -> bool:
    """--progress / --no-progress, or by default only when stderr is a terminal."""
    return sys.stderr.isatty() if option is None else option


class Scale(str, Enum):
    linear = "linear"
    log = "log"


class Metric(str, Enum):
    range = "range"
    cov = "cov"


class Mode(str, Enum):
    composite = "composite"
    mip = "mip"


class ErrorKind(str, Enum):
    data = "data"
    colour = "colour"


INPUT_HELP = (f"A data set, optionally sized: {describe_inputs()}; or input files: a .npy file holding a "
              "(T, nz, ny, nx) array, a directory or glob of per-step .npy or raw files, a NetCDF/HDF5/Zarr "
              "file (PATH:VARIABLE), or a VTK .pvd series or .vti files; or a store written by 'tspvol build'.")
PROGRESS_HELP = "Show progress bars on stderr (default: when stderr is a terminal)."
PROGRESS_OPTION = typer.Option(None, "--progress/--no-progress", help=PROGRESS_HELP, show_default=False)


# ----------------------------------------------------------------------------- option groups
def _option(option, annotation) -> Any:
    """A dataclass field that is also a command-line option (``annotation`` is its type for typer)."""
    return field(default=option.default, metadata={"option": option, "annotation": annotation})


class OptionGroup:
    """A dataclass of options that several commands share (see :func:`_command`)."""

    @classmethod
    def parameters(cls) -> list[inspect.Parameter]:
        return [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.metadata["option"],
                                  annotation=f.metadata["annotation"]) for f in dataclasses.fields(cls)]

    @classmethod
    def take(cls, values: dict[str, Any]) -> "OptionGroup":
        return cls(**{f.name: values.pop(f.name) for f in dataclasses.fields(cls)})


def _command(func):
    """Gives the command every option of each :class:`OptionGroup` it takes as a parameter,
    and calls it with one group value per such parameter."""
    hints = typing.get_type_hints(func)
    groups: dict[str, type[OptionGroup]] = {}
    params: list[inspect.Parameter] = []
    for p in inspect.signature(func).parameters.values():
        kind = hints.get(p.name)
        if isinstance(kind, type) and issubclass(kind, OptionGroup):
            groups[p.name] = kind
            params.extend(kind.parameters())
        else:
            params.append(p.replace(kind=inspect.Parameter.KEYWORD_ONLY, annotation=hints.get(p.name, p.annotation)))

    @functools.wraps(func)
    def run(**values):
        taken = {name: kind.take(values) for name, kind in groups.items()}
        return func(**values, **taken)

    run.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    run.__annotations__ = {p.name: p.annotation for p in params}
    return run


@dataclass
class InputOptions(OptionGroup):
    """How INPUT is read and its tree built (refused when INPUT is a store, which has both)."""

    var: Optional[str] = _option(typer.Option(
        None, "--var", help="Variable to read from a NetCDF/HDF5/Zarr/VTK input.", show_default=False), Optional[str])
    time_dim: Optional[str] = _option(typer.Option(
        None, "--time-dim", help="Name of the time dimension (default: the time-like or first one).",
        show_default=False), Optional[str])
    shape: Optional[str] = _option(typer.Option(
        None, "--shape", metavar="NZ,NY,NX", help="Shape of each raw file's step.", show_default=False), Optional[str])
    dtype: Optional[str] = _option(typer.Option(
        None, "--dtype", help="Data type of raw files, such as float32 or '<i2'.", show_default=False), Optional[str])
    spacing: Optional[str] = _option(typer.Option(
        None, "--spacing", metavar="SX,SY,SZ",
        help="Voxel spacing in world units, overriding what the input says (default: the input's, else 1,1,1).",
        show_default=False), Optional[str])
    origin: Optional[str] = _option(typer.Option(
        None, "--origin", metavar="X,Y,Z", help="World position of voxel (0, 0, 0), overriding the input's.",
        show_default=False), Optional[str])
    brick: Optional[int] = _option(typer.Option(
        None, help="Leaf brick size of the tree, a power of two from 8 to 128 (default: the largest from 8 to 32 "
                   "that gives at least 64 leaves).", show_default=False),
        Optional[int])
    metric: Optional[Metric] = _option(typer.Option(
        None, help="Error metric: range (fraction of the data range; the default) or cov (the paper's).",
        show_default=False), Optional[Metric])

    def reader_options(self) -> dict[str, Any]:
        shape = None if self.shape is None else tuple(int(v) for v in parse_numbers(self.shape, 3, "'--shape'", "64,64,128"))
        options = {"var": self.var, "time_dim": self.time_dim, "dtype": self.dtype, "shape": shape}
        return {k: v for k, v in options.items() if v is not None}

    def build_options(self) -> dict[str, Any]:
        spacing = None if self.spacing is None else parse_numbers(self.spacing, 3, "'--spacing'", "0.5,0.5,1")
        origin = None if self.origin is None else parse_numbers(self.origin, 3, "'--origin'", "0,0,-10")
        options = {"brick": self.brick, "metric": None if self.metric is None else self.metric.value,
                   "spacing": spacing, "origin": origin}
        return {k: v for k, v in options.items() if v is not None}

    def given(self) -> list[str]:
        """The options given, as the user wrote them."""
        return ["--" + f.name.replace("_", "-") for f in dataclasses.fields(self) if getattr(self, f.name) is not None]


@dataclass
class ViewOptions(OptionGroup):
    """The frame: image size, camera, transfer function, sampling and shading."""

    width: int = _option(typer.Option(DEFAULT_WIDTH, min=1, help="Image width in pixels."), int)
    height: int = _option(typer.Option(DEFAULT_HEIGHT, min=1, help="Image height in pixels."), int)
    azimuth: float = _option(typer.Option(
        DEFAULT_AZIMUTH, help="Camera azimuth in degrees (0 = looking from the +z side)."), float)
    elevation: float = _option(typer.Option(DEFAULT_ELEVATION, help="Camera elevation in degrees."), float)
    zoom: float = _option(typer.Option(DEFAULT_ZOOM, help="Zoom factor (1 frames the whole volume)."), float)
    fov: Optional[float] = _option(typer.Option(
        None, help="Vertical field of view in degrees; omit for orthographic."), Optional[float])
    colormap: str = _option(typer.Option(DEFAULT_COLORMAP, help="Matplotlib colour map name."), str)
    opacity: Optional[str] = _option(typer.Option(
        None, metavar="V:A,V:A,...",
        help="Opacity control points value:alpha (alpha per voxel length), ascending in value. "
             "Default: chosen from the data's values (a ramp from their 25th to their 99.5th percentile)."),
        Optional[str])
    value_range: Optional[str] = _option(typer.Option(
        None, "--range", metavar="LO,HI",
        help="Colour range (default: the opacity ramp's when --opacity is left out, else the data's range)."),
        Optional[str])
    scale: Scale = _option(typer.Option(Scale.linear, help="Colour scale."), Scale)
    step: float = _option(typer.Option(
        DEFAULT_STEP, help="Sample step along rays, in voxel lengths (the smallest voxel spacing)."), float)
    shading: bool = _option(typer.Option(
        False, "--shading/--no-shading", help="Gradient Blinn-Phong shading with a head light."), bool)
    background: str = _option(typer.Option(
        "0,0,0", metavar="R,G,B", help="Background colour, components in [0, 1]."), str)
    mode: Mode = _option(typer.Option(
        Mode.composite, help="composite (front-to-back compositing) or mip (maximum intensity projection)."), Mode)

    def settings(self):
        """The settings these options describe, checked now (before any slow work); the camera
        is chosen later, for the tree (:meth:`camera`)."""
        import tspvol

        points = parse_pairs(self.opacity, "'--opacity'", "1:0,3.8:0.03") if self.opacity is not None else None
        lo_hi = parse_numbers(self.value_range, 2, "'--range'", "1,3.8") if self.value_range is not None else None
        background = parse_numbers(self.background, 3, "'--background'", "1,1,1")
        tf = tspvol.TransferFunction(self.colormap, points, range=lo_hi, scale=self.scale.value)
        return tspvol.RenderSettings(self.width, self.height, None, tf, step=self.step, shading=self.shading,
                                     background=background, mode=self.mode.value)

    def camera(self, tree):
        import tspvol

        return tspvol.Camera.orbit(tree, azimuth=self.azimuth, elevation=self.elevation, zoom=self.zoom, fov=self.fov)


@dataclass
class ToleranceOptions(OptionGroup):
    """How close to the exact frame: a quality target in dB or a time budget (the cheapest
    frame that meets the one, the best one within the other), or the raw tolerances."""

    psnr: Optional[float] = _option(typer.Option(
        None, "--psnr", min=0.0, metavar="DB",
        help="Quality target: each frame as fast as its predicted PSNR against the exact frame allows, at "
             "least DB (40 is hard to tell from exact; inf = exact). Needs a store of format version 2."),
        Optional[float])
    ms: Optional[float] = _option(typer.Option(
        None, "--ms", min=0.0, metavar="MS",
        help="Time budget: each frame the best predicted quality within MS milliseconds."), Optional[float])
    spatial_tol: float = _option(typer.Option(
        0.0, "--spatial-tol", "--ts", min=0.0, help="Advanced: spatial error tolerance (0 = exact)."), float)
    temporal_tol: float = _option(typer.Option(
        0.0, "--temporal-tol", "--tt", min=0.0, help="Advanced: temporal error tolerance (0 = exact)."), float)
    error: ErrorKind = _option(typer.Option(
        ErrorKind.data, "--error",
        help="Advanced: what the tolerances are compared with: data (the build's statistics) or colour "
             "(colour errors under the transfer function, premultiplied RGBA per voxel length)."), ErrorKind)

    def quality(self) -> dict[str, Any]:
        """The keywords of ``Renderer.render`` these options give (besides the tolerances)."""
        return {"error": self.error.value, "target_psnr": self.psnr, "target_ms": self.ms}

    def describe(self) -> str:
        if self.psnr is not None:
            return f"psnr>={self.psnr:g} dB"
        if self.ms is not None:
            return f"ms<={self.ms:g}"
        colour = " (colour)" if self.error is ErrorKind.colour else ""
        return f"ts={self.spatial_tol:g} tt={self.temporal_tol:g}{colour}"


@dataclass
class ClusterOptions(OptionGroup):
    """Where the work runs: this machine, or a Dask cluster."""

    scheduler: Optional[str] = _option(typer.Option(
        None, "--scheduler", metavar="ADDRESS",
        help="Run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786; started with 'dask scheduler' "
             "and 'dask worker ADDRESS'). The store must be where every worker reaches it (a shared file system or "
             "s3://...). Default: this machine.", show_default=False), Optional[str])

    def client(self):
        """The cluster's client (None without --scheduler), connected now: an address that
        does not answer fails at once."""
        if self.scheduler is None:
            return None
        from .distributed.cluster import client_for

        return client_for(self.scheduler)


@dataclass
class RendererOptions(OptionGroup):
    reference: bool = _option(typer.Option(
        False, "--reference", help="Use the reference renderer (plain ray march, no tree)."), bool)
    memory_budget: Optional[str] = _option(typer.Option(
        None, help="Renderer cache budget, e.g. 512MB (default: the package default)."), Optional[str])
    threads: Optional[int] = _option(typer.Option(None, min=1, help="Render threads (default: all cores)."),
                                     Optional[int])

    def renderer(self, tree, settings, client=None):
        import tspvol

        return tspvol.Renderer(tree, settings, memory_budget=self.memory_budget, threads=self.threads, client=client)


# ----------------------------------------------------------------------------- trees from INPUT
def _is_store(spec: str) -> bool:
    """Whether ``spec`` is a directory that a tspvol build wrote (a plain Zarr group is input)."""
    import json

    try:
        with open(os.path.join(spec, "zarr.json")) as f:
            return "tspvol" in json.load(f).get("attributes", {})
    except (OSError, ValueError, AttributeError):
        return False


def _load(spec: str, inputs: InputOptions, progress: bool):
    """The INPUT array or reader, with a spinner while a data set is generated."""
    from rich.console import Console

    status = Console(stderr=True).status(f"loading {spec}") if progress else nullcontext()
    with status:
        return load_input(spec, **inputs.reader_options())


def _check_step(t: int, steps: int) -> None:
    # Checked before the build, which the same error would otherwise wait for.
    if not 0 <= t < steps:
        raise StepOutOfRangeError(f"step {t} is out of range: the series has steps 0 to {steps - 1}")


def _tree_of(spec: str, inputs: InputOptions, show: bool, check_step: Optional[int] = None, client=None):
    """The tree INPUT names, with the array it was built from (None for a store) and the
    physical time of each step when the input has them. A directory is opened as a store when
    it is one, else read as input files; a URL (s3://...) is a store. With a cluster's
    ``client`` INPUT must be a store (the workers open it)."""
    import numpy as np

    import tspvol
    from .distributed.storage import is_url

    if client is not None and not (_is_store(spec) or is_url(spec)):
        raise ParameterError(f"--scheduler renders a store that every worker reaches; {spec!r} is not a store: "
                             "build one first with 'tspvol build INPUT -o STORE --scheduler ...'")
    if is_url(spec) or _is_store(spec):
        given = inputs.given()
        if given:
            raise ParameterError(f"{spec!r} is a tspvol store, which holds its tree: {', '.join(given)} "
                                 f"{'applies' if len(given) == 1 else 'apply'} only when building from input files "
                                 "(rebuild with 'tspvol build' to change them)")
        tree = tspvol.open(spec)
        if check_step is not None:
            _check_step(check_step, tree.steps)
        return tree, None, _times(tree, tree.steps)
    data = _load(spec, inputs, show)
    if check_step is not None:
        _check_step(check_step, data.shape[0])
    tree = tspvol.build(data, progress=show, **inputs.build_options())
    times = _times(tree, tree.steps) or _times(data, tree.steps)
    return tree, (data if isinstance(data, np.ndarray) else None), times


def _times(source, steps: int):
    """Physical times of the steps, when the input or store records them."""
    times = getattr(source, "times", None)
    if times is None:
        return None
    try:
        values = [float(x) for x in times]
    except (TypeError, ValueError):
        return None
    return values if len(values) == steps else None


# ----------------------------------------------------------------------------- build
@app.command("build", short_help="Build a tree from INPUT and write it to a store.")
@_command
def build_store(
    input: str = typer.Argument(..., metavar="INPUT", help=INPUT_HELP, show_default=False),
    out: str = typer.Option(..., "--out", "-o", help="The store to write: a directory (replaced if it is a store), "
                            "or an object store URL such as s3://bucket/run.tsp.", show_default=False),
    inputs: InputOptions = None,
    cluster: ClusterOptions = None,
    progress: Optional[bool] = PROGRESS_OPTION,
) -> None:
    """Build the TSP tree of INPUT, reading it one step at a time, and write the tree and its
    bricks to a store that `tspvol render/serve/animate` and `tspvol.open` read. The store
    appears only when complete; a refused or interrupted build leaves nothing behind."""
    import tspvol

    show = _show_progress(progress)
    client = cluster.client()  # an address that does not answer fails before the input is read
    data = _load(input, inputs, show)
    clock = time.perf_counter()
    tree = tspvol.build(data, str(out), progress=show, client=client, **inputs.build_options())
    seconds = time.perf_counter() - clock
    mb = tree.data_nbytes / 1e6
    print(f"wrote {out}: {tree.shape[0]} steps of {tree.shape[3]} x {tree.shape[2]} x {tree.shape[1]}, "
          f"{tree.summary()['leaves']} bricks a step, {mb:.1f} MB of float32 in {seconds:.1f} s ({mb / max(seconds, 1e-9):.0f} MB/s)")


# ----------------------------------------------------------------------------- render
def _check_png(path: Path) -> None:
    if path.suffix.lower() != ".png":
        raise typer.BadParameter(f"the output is written as PNG; give a .png file name, got {str(path)!r}", param_hint="'-o'")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise typer.BadParameter(f"directory {str(parent)!r} does not exist", param_hint="'-o'")


@app.command(short_help="Render one frame to a PNG.")
@_command
def render(
    input: str = typer.Argument(..., metavar="INPUT", help=INPUT_HELP, show_default=False),
    out: Path = typer.Option(..., "-o", "--out", help="Output PNG file.", show_default=False),
    t: int = typer.Option(0, "--t", "-t", help="Time step to render."),
    colorbar: bool = typer.Option(False, "--colorbar/--no-colorbar",
                                  help="Burn in a colour bar titled with the variable's name and units."),
    label: bool = typer.Option(False, "--label/--no-label", help="Burn in the step (and its date or physical time)."),
    axes: bool = typer.Option(False, "--axes/--no-axes", help="Burn in an axes triad (x, y, z: red, green, blue)."),
    tolerances: ToleranceOptions = None,
    view: ViewOptions = None,
    inputs: InputOptions = None,
    renderer_options: RendererOptions = None,
    cluster: ClusterOptions = None,
    progress: Optional[bool] = PROGRESS_OPTION,
) -> None:
    """Render one frame of INPUT to a PNG and print the frame's statistics."""
    _check_png(out)
    settings = view.settings()  # checked before the slow part
    show = _show_progress(progress)
    client = cluster.client()
    tree, _, _ = _tree_of(input, inputs, show, check_step=t, client=client)
    renderer = renderer_options.renderer(tree, settings.replace(camera=view.camera(tree)), client)
    ts, tt = tolerances.spatial_tol, tolerances.temporal_tol
    frame = renderer.render_reference(t) if renderer_options.reference else renderer.render(t, ts, tt, **tolerances.quality())
    if colorbar or label or axes:
        import imageio.v3 as iio

        from .annotate import burn_in

        iio.imwrite(out, burn_in(frame, renderer, colorbar=colorbar, label=label, axes=axes), extension=".png")
    else:
        frame.save(out)
    typer.echo(frame_summary(frame, renderer_options.reference, tolerances.describe(), out))


def frame_summary(frame, reference: bool, quality: str, out: Path) -> str:
    """The frame's statistics in one line; ``quality`` says what it was rendered for."""
    s = frame.stats
    head = f"step {frame.t} {frame.width}x{frame.height}"
    if reference:
        return f"{head} reference: {s['ms']:.1f} ms, {s['samples']} samples -> {out}"
    predicted = s.get("predicted_psnr", math.nan)
    psnr = "" if math.isnan(predicted) else f"predicted PSNR {predicted:.1f} dB; "
    return (
        f"{head} {quality}: {s['ms']:.1f} ms; {psnr}"
        f"(traverse {s.get('traverse_ms', 0.0):.1f}, render {s.get('render_ms', 0.0):.1f}, composite {s.get('composite_ms', 0.0):.1f}); "
        f"items mean/data/skipped {s['items_mean']}/{s['items_data']}/{s['items_skipped']}; "
        f"images reused/rendered {s['images_reused']}/{s['images_rendered']}; "
        f"bricks {s['bricks_loaded']} ({s['bytes_read'] / 1e6:.2f} MB); {s['samples']} samples -> {out}"
    )


# ----------------------------------------------------------------------------- info
DEFAULT_INFO_TOLERANCES = ["0:0", "0:0.01", "0.01:0", "0.05:0.05"]


@app.command(short_help="Print the tree's summary and selection counts.")
@_command
def info(
    input: str = typer.Argument(..., metavar="INPUT", help=INPUT_HELP, show_default=False),
    tol: Optional[list[str]] = typer.Option(
        None, metavar="TS:TT",
        help=f"A spatial:temporal tolerance pair to count the selection at; repeat for more "
             f"(default: {' '.join(DEFAULT_INFO_TOLERANCES)})."),
    inputs: InputOptions = None,
    progress: Optional[bool] = PROGRESS_OPTION,
) -> None:
    """Print the summary of INPUT's TSP tree (building it unless INPUT is a store) and, per
    step, how many items the traversal selects at a few tolerances."""
    from rich.console import Console

    tolerances = [p for text in (tol or DEFAULT_INFO_TOLERANCES) for p in parse_pairs(text, "'--tol'", "0:0.01")]
    for ts, tt in tolerances:
        if ts < 0 or tt < 0:  # as the renderer, but before the build rather than after it
            raise typer.BadParameter(f"tolerances must be >= 0, got {ts:g}:{tt:g}", param_hint="'--tol'")
    show = _show_progress(progress)
    clock = time.perf_counter()
    tree, _, _ = _tree_of(input, inputs, show)
    build_s = time.perf_counter() - clock

    console = Console()
    console.print(summary_table(tree.summary(), build_s, input))
    console.print(selection_table(tree, tolerances))


def summary_table(summary: dict[str, Any], build_s: float, title: str):
    """The tree's summary as a table; ``build_s`` is the build's time (a store's own build time
    from its metadata is shown when it has one)."""
    from rich.table import Table

    table = Table(title=f"TSP tree of {title}", show_header=False)
    table.add_column("", style="bold")
    table.add_column("")
    T, nz, ny, nx = summary["shape"]
    lo, hi = summary["value_range"]
    name = summary.get("long_name") or summary.get("name")
    units = summary.get("units")
    time_units = summary.get("time_units")
    if summary.get("calendar"):
        time_units = f"{time_units}, {summary['calendar']} calendar"
    times = summary.get("times")
    rows = [
        ("shape", f"{T} steps x {nz} x {ny} x {nx} (T, nz, ny, nx)"),
        ("source", summary.get("source")),
        ("variable", None if not name else name + (f" ({units})" if units else "")),
        ("spacing", ", ".join(f"{v:g}" for v in summary["spacing"]) + " (x, y, z)"),
        ("origin", ", ".join(f"{v:g}" for v in summary["origin"]) + " (x, y, z)"),
        ("times", None if times is None else f"{times[0]:g} to {times[1]:g}" + (f" ({time_units})" if time_units else "")),
        ("value range", f"{lo:.6g} to {hi:.6g}" + (f" {units}" if units else "")),
        ("missing voxels (NaN)", summary.get("missing_voxels")),
        ("brick", str(summary["brick"])),
        ("metric", summary["metric"]),
        ("nodes", str(summary["nodes"])),
        ("leaves", str(summary["leaves"])),
        ("spans per node", str(summary["spans_per_node"])),
        ("tree size", f"{summary['tree_bytes'] / 1e6:.3f} MB"),
        ("data size", f"{summary['data_bytes'] / 1e6:.3f} MB (float32)"),
        ("tree / data", f"{summary['tree_percent_of_data']:.3f}%"),
        ("build time", f"{summary['build_seconds']:.2f} s (when the store was built)" if summary.get("build_seconds")
         else f"{build_s:.2f} s"),
    ]
    for key, value in rows:
        if value is not None:
            table.add_row(key, value)
    return table


def selection_table(tree, tolerances: list[tuple[float, float]]):
    """Items selected per step, one column per tolerance pair: DATA / MEAN counts, and how many
    of them have a span that starts at this step (an animation must render those anew)."""
    from rich.table import Table

    table = Table(title="items selected per step: DATA / MEAN (spans starting at the step)")
    table.add_column("step", justify="right")
    for ts, tt in tolerances:
        table.add_column(f"ts={ts:g} tt={tt:g}", justify="right")
    for t in range(tree.steps):
        cells = []
        for ts, tt in tolerances:
            items = tree.select(t, ts, tt)
            data_items = int((items["kind"] == 1).sum())
            starting = int((items["a"] == t).sum())
            cells.append(f"{data_items} / {len(items['kind']) - data_items} ({starting})")
        table.add_row(str(t), *cells)
    return table


# ----------------------------------------------------------------------------- demo
@app.command(short_help="Repeat the paper's shock-wave experiments.")
def demo(
    out: Path = typer.Option(Path("tspvol-demo"), "--out", "-o", help="Directory for frames, movie and report."),
    width: int = typer.Option(300, min=1, help="Image width in pixels (the paper's 300)."),
    height: int = typer.Option(300, min=1, help="Image height in pixels."),
    quick: bool = typer.Option(False, "--quick", help="A small shock wave (128 x 32 x 32, 8 steps) for a fast check."),
    progress: Optional[bool] = PROGRESS_OPTION,
) -> None:
    """Repeat the paper's shock-wave experiments (Tables 2, 3, 6): build the tree, render the
    animation at temporal tolerance 0 and 0.01 and with the reference renderer, render one step
    at four spatial tolerances, and write frames, an MP4 and report.md / report.json."""
    from . import demo as demo_module

    if out.exists() and not out.is_dir():
        raise typer.BadParameter(f"{str(out)!r} exists and is not a directory", param_hint="'--out'")
    report = demo_module.run(out, width=width, height=height, quick=quick, progress=_show_progress(progress))
    _print_demo_summary(report, out)


def _print_demo_summary(report: dict, out: Path) -> None:
    from .demo import psnr_text, ratio_text

    t2, t3, t6 = report["table2"], report["table3"]["rows"], report["table6"]["totals"]
    spatial = ", ".join(f"ts={r['spatial_tol']:g}: {ratio_text(r['speedup'])}x" for r in t3 if r["step"] == 0)
    typer.echo(
        f"tree {t2['tree_percent_of_data']:.3f}% of data, built in {t2['build_s']:.2f} s; "
        f"step 0 speed-ups {spatial}; animation at tt=0.01 {ratio_text(t6['speedup'])}x faster "
        f"(per step {ratio_text(t6['speedup_min_after_step0'])} to {ratio_text(t6['speedup_max_after_step0'])}), "
        f"lowest PSNR {psnr_text(t6['psnr_min_db'])} dB"
    )
    typer.echo(f"report: {out / 'report.md'} ({report['timings_s']['total_s']:.1f} s)")


# ----------------------------------------------------------------------------- serve
@app.command(short_help="View INPUT in a web browser.")
@_command
def serve(
    input: str = typer.Argument(..., metavar="INPUT", help=INPUT_HELP, show_default=False),
    port: int = typer.Option(8000, min=0, max=65535, help="TCP port (0: any free port)."),
    host: str = typer.Option("127.0.0.1", help="Address to listen on; 0.0.0.0 opens the viewer to the network."),
    memory_budget: str = typer.Option("256MB", help="Cache budget of each page's renderer (bricks and partial images)."),
    sessions: int = typer.Option(8, min=1, help="Pages (browser tabs) served at once; beyond, an idle one makes way or the new page waits (503)."),
    max_size: int = typer.Option(2048, min=8, max=16384, help="Largest image side a page may ask for, in pixels."),
    threads: Optional[int] = typer.Option(None, min=1, help="Render threads per frame (default: all cores)."),
    inputs: InputOptions = None,
    cluster: ClusterOptions = None,
    progress: Optional[bool] = PROGRESS_OPTION,
) -> None:
    """Serve a viewer of INPUT at http://HOST:PORT/: time slider and playback, tolerance
    sliders, colour map and opacity editor, orbit and zoom, per-frame statistics. Ctrl-C stops
    the server."""
    from . import _units
    from .server import bind, create_app, run
    from .server import address as server_address

    budget = _units.parse_bytes(memory_budget, "--memory-budget")
    sock = bind(host, port)  # before the build, so that a port in use fails at once
    try:
        show = _show_progress(progress)
        client = cluster.client()
        tree, data, times = _tree_of(input, inputs, show, client=client)
        url = server_address(sock)

        def ready() -> None:
            typer.echo(f"tspvol viewer of {input} at {url} (Ctrl-C stops it)")

        application = create_app(tree, data=data, title=input, times=times, memory_budget=budget,
                                 max_sessions=sessions, max_side=max_size, threads=threads, on_ready=ready,
                                 client=client)
        del data
    except BaseException:
        sock.close()
        raise
    run(application, sock=sock)
    typer.echo("tspvol viewer stopped")


# ----------------------------------------------------------------------------- animate
@app.command(short_help="Render steps to an MP4 or GIF.")
@_command
def animate(
    input: str = typer.Argument(..., metavar="INPUT", help=INPUT_HELP, show_default=False),
    out: Path = typer.Option(..., "-o", "--out", help="Output movie, .mp4 or .gif.", show_default=False),
    steps: Optional[str] = typer.Option(None, metavar="START:STOP[:STRIDE]",
                                        help="Steps to render, STOP exclusive, e.g. 0:30 (default: every step)."),
    orbit: Optional[float] = typer.Option(None, metavar="DEGREES",
                                          help="Turn the camera by DEGREES about the vertical axis over the movie."),
    fps: float = typer.Option(10.0, min=0.1, max=240.0, help="Frames per second of the movie."),
    colorbar: bool = typer.Option(True, "--colorbar/--no-colorbar", help="Burn in a colour bar."),
    label: bool = typer.Option(True, "--label/--no-label", help="Burn in the step (and its date or physical time)."),
    axes: bool = typer.Option(True, "--axes/--no-axes", help="Burn in an axes triad (x, y, z: red, green, blue)."),
    stats: Optional[Path] = typer.Option(None, help="Per-frame statistics CSV (default: OUT with .stats.csv)."),
    tolerances: ToleranceOptions = None,
    view: ViewOptions = None,
    inputs: InputOptions = None,
    renderer_options: RendererOptions = None,
    cluster: ClusterOptions = None,
    progress: Optional[bool] = PROGRESS_OPTION,
) -> None:
    """Render steps of INPUT to a movie (MP4 or GIF) of exactly WIDTH x HEIGHT, with a
    per-frame statistics CSV beside it, and print a summary."""
    from . import animate as animation

    try:
        animation._check_movie_path(out)
    except TspvolError as exc:
        raise typer.BadParameter(str(exc), param_hint="'-o'") from None
    settings = view.settings()  # checked before the slow part
    show = _show_progress(progress)

    client = cluster.client()
    tree, data, times = _tree_of(input, inputs, show, client=client)
    del data
    chosen = animation.parse_steps(steps, tree.steps) if steps is not None else range(tree.steps)
    renderer = renderer_options.renderer(tree, settings.replace(camera=view.camera(tree)), client)
    movie = animation.animate(renderer, out, chosen, spatial_tol=tolerances.spatial_tol,
                              temporal_tol=tolerances.temporal_tol, quality=tolerances.quality(), orbit=orbit,
                              fps=fps, colorbar=colorbar,
                              label=label, axes=axes, times=times, stats=True if stats is None else stats,
                              progress=show, reference=renderer_options.reference)
    rows = movie.rows
    reused = sum(r["images_reused"] for r in rows)
    made = sum(r["images_rendered"] for r in rows)
    typer.echo(
        f"{movie.frames} frames {movie.width}x{movie.height} at {movie.fps:g} fps -> {movie.path}; "
        f"render {movie.render_s:.2f} s ({1000 * movie.render_s / movie.frames:.1f} ms per frame), "
        f"images reused/rendered {reused}/{made}; stats -> {movie.stats_path}"
    )


# ----------------------------------------------------------------------------- verify
@app.command(short_help="Check every chunk and table of a store.")
def verify(
    store: Path = typer.Argument(..., metavar="STORE", help="A store written by 'tspvol build'.", show_default=False),
    repair: bool = typer.Option(False, "--repair",
                                help="First put back a store that a killed build left moved aside (when nothing is "
                                     "at STORE), and remove the .partial-PID and .old-PID folders of builds whose "
                                     "process no longer runs."),
) -> None:
    """Check STORE as a read would, all of it: its metadata, every array's metadata, the
    tables (checksums, content hashes, agreement with each other) and every brick chunk
    (presence, size, file type, checksum, content hash, value range), and look for folders
    that killed builds left beside it. Prints one line per problem, naming the file, then a
    summary; exit code 0 when the store is sound, 1 when anything is wrong, 2 when STORE is
    not there or the arguments are wrong (see docs/store.md)."""
    from . import _core

    if repair:
        for line in _core.repair_store(str(store)):
            typer.echo(line)
    problems, notes, summary = _core.verify_store(str(store))
    for line in problems + notes:
        typer.echo(line)
    typer.echo(f"{summary}: {len(problems)} problem{'' if len(problems) == 1 else 's'}" if problems else f"{summary}: sound")
    if problems:
        raise typer.Exit(1)


if __name__ == "__main__":
    main()
