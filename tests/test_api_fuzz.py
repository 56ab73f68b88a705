"""A random-argument fuzzer of the public API: every call either works or raises a
``tspvol.errors`` class (which subclasses the built-in one that fits); no bare TypeError from
``float()``, no PanicException, no hang. Seeded, so a failure names a call that can be rerun.

``TSPVOL_FUZZ_CALLS`` sets the number of calls (default 3000; ``make fuzz`` runs more)."""

from __future__ import annotations

import math
import os
import random

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001
from render_helpers import build, smooth_series

CALLS = int(os.environ.get("TSPVOL_FUZZ_CALLS", "3000"))

#: Values a careless or hostile caller passes where a number, a string or a sequence goes.
POOL = [
    None, True, False, "no", "", "abc", "1", "viridis", b"x", -1, 0, 1, 2, 3, 7, 2**31, 2**64, -(2**64), 0.5, 1e-40,
    1e-8, 1e300, -0.5, math.nan, math.inf, -math.inf, [], [1], [1, 2], (1, 2, 3), (0.0, 0.0, 0.0), (1, 2, 3, 4),
    [(0, 0.1)], [(1, 0.5), (0, 0.1)], [("a", 1)], {}, object(), complex(1, 1), np.float32(1.5), np.int64(3),
    np.array([1.0, 2.0, 3.0]), np.array([[1, 2], [3, 4]]), np.bool_(True), range(3), (math.nan, 1.0, 2.0),
]


@pytest.fixture(scope="module")
def tree():
    return build(smooth_series(3, 9, 10, 11, seed=2), brick=8)


def _calls(tree):
    """Public calls, each a function of a list of arguments and a default argument list."""
    cam = tspvol.Camera.orbit(tree)
    tf = tspvol.TransferFunction(opacity=[(1.0, 0.0), (3.0, 0.2)])
    renderer = tspvol.Renderer(tree, 12, 10, cam, tf)
    settings = tspvol.RenderSettings(12, 10)
    return [
        ("Camera", lambda a: tspvol.Camera(*a), [(30, 4, 40), (5, 4, 5), (0, 1, 0), None, None]),
        ("Camera.orbit", lambda a: tspvol.Camera.orbit(tree, *a), [30, 20, 1.0, None]),
        ("TransferFunction", lambda a: tspvol.TransferFunction(*a), ["viridis", [(1, 0.1)], None, "linear", None]),
        ("TransferFunction.ramp", lambda a: tspvol.TransferFunction.ramp(*a), [1.0, 3.0, 0.2]),
        ("RenderSettings", lambda a: tspvol.RenderSettings(*a), [12, 10, None, None, 0.5, False, (0, 0, 0), 0.99,
                                                                  "composite"]),
        ("settings.replace", lambda a: settings.replace(width=a[0], step=a[1], shading=a[2]), [20, 1.0, True]),
        ("Renderer", lambda a: tspvol.Renderer(tree, *a), [12, 10, None, None, 0.5, False, (0, 0, 0), None,
                                                          "composite"]),
        ("Renderer.render", lambda a: renderer.render(*a), [1, 0.0, 0.0]),
        ("Renderer.render_reference", lambda a: renderer.render_reference(*a), [1]),
        ("Renderer.iter_time", lambda a: list(renderer.iter_time(*a)), [[0, 1], 0.0, 0.0]),
        ("Renderer.settings", lambda a: setattr(renderer, "settings", a[0]), [settings]),
        ("Renderer.camera", lambda a: setattr(renderer, "camera", a[0]), [cam]),
        ("Renderer.transfer_function", lambda a: setattr(renderer, "transfer_function", a[0]), [tf]),
        ("Renderer.size", lambda a: setattr(renderer, "size", a[0]), [(12, 10)]),
        ("Renderer.step", lambda a: setattr(renderer, "step", a[0]), [0.5]),
        ("Renderer.shading", lambda a: setattr(renderer, "shading", a[0]), [False]),
        ("Renderer.background", lambda a: setattr(renderer, "background", a[0]), [(0, 0, 0)]),
        ("Tree.select", lambda a: tree.select(*a), [1, 0.0, 0.0, None]),
        ("Tree.read_step", lambda a: tree.read_step(*a), [1]),
        ("build", lambda a: tspvol.build(a[0], brick=a[1], metric=a[2], spacing=a[3], origin=a[4], progress=False),
         [np.ones((2, 9, 9, 9), np.float32), 8, "range", None, None]),
        ("open", lambda a: tspvol.open(*a), ["/nonexistent/store"]),
        ("open_reader", lambda a: tspvol.readers.open_reader(*a), [np.ones((2, 4, 4, 4), np.float32)]),
    ]


def test_random_arguments_raise_typed_errors_only(tree):
    rng = random.Random(20261218)
    calls = _calls(tree)
    untyped = []
    for i in range(CALLS):
        name, call, defaults = rng.choice(calls)
        args = list(defaults)
        # One argument, sometimes two, replaced by something from the pool.
        for _ in range(1 if rng.random() < 0.7 else 2):
            args[rng.randrange(len(args))] = rng.choice(POOL)
        try:
            call(args)
        except tspvol.errors.TspvolError:
            pass
        except BaseException as exc:  # noqa: BLE001 - PanicException derives from BaseException
            untyped.append(f"call {i}: {name}({', '.join(map(repr, args))}) -> {type(exc).__name__}: {exc}")
    assert not untyped, f"{len(untyped)} of {CALLS} calls raised untyped errors:\n" + "\n".join(untyped[:20])
