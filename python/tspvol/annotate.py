"""Labels drawn into frames (Pillow): a colour bar with the variable's name and units, the step
and physical time, and an axes triad, each optional, placed in the frame's corners and margins
so that they never overlap one another; also the text strips of the demo's movie.

Layout: the step label goes top left, the colour bar (title above it, tick values to its left)
at the right edge, the triad in a bottom corner. Each element is placed at the first of its
candidate positions that lies inside the frame and clear of the elements placed before it
(label, then colour bar, then triad); the colour bar shortens to fit, and an element with no
room at all (a very small frame) is left out rather than drawn over another one.

The triad shows the world's x, y and z axes (red, green, blue) as the camera projects them:
an arrow's direction is its axis's direction on the screen, its length the axis's
foreshortening (an axis pointing at the viewer is a dot), the axis farthest from the viewer
drawn first. It has no scale.

>>> import numpy as np, tspvol
>>> from tspvol.annotate import burn_in
>>> tree = tspvol.build(tspvol.datasets.shock_wave(nx=64, ny=16, nz=16, steps=2), brick=16, progress=False)
>>> r = tspvol.Renderer(tree, 160, 120)
>>> burn_in(r.render(1), r, name="density", units="kg/m^3").shape
(120, 160, 3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import ParameterError

__all__ = ["Box", "Annotation", "burn_in", "text_strip", "camera_axes", "font"]

WHITE = (255, 255, 255)
#: The triad's axis colours: x red, y green, z blue (light enough to read on black).
AXIS_COLOURS = {"x": (235, 64, 52), "y": (64, 201, 84), "z": (77, 140, 255)}


@dataclass(frozen=True)
class Box:
    """A pixel rectangle ``[x0, x1) x [y0, y1)`` (x to the right, y down)."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    def intersects(self, other: "Box") -> bool:
        return self.x0 < other.x1 and other.x0 < self.x1 and self.y0 < other.y1 and other.y0 < self.y1

    def inside(self, width: int, height: int) -> bool:
        return 0 <= self.x0 and 0 <= self.y0 and self.x1 <= width and self.y1 <= height


def font(size: int):
    """Pillow's default font at ``size`` pixels (the fixed bitmap font without FreeType)."""
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType
        return ImageFont.load_default()


def _text_size(text: str, face, stroke: int) -> tuple[int, int, int, int]:
    """(width, height, dx, dy): the ink box of ``text`` and the offset at which to draw it
    (anchor left-ascender) so that its ink starts at (0, 0)."""
    from PIL import Image, ImageDraw

    x0, y0, x1, y1 = ImageDraw.Draw(Image.new("L", (1, 1))).textbbox((0, 0), text, font=face, anchor="la",
                                                                       stroke_width=stroke)
    return x1 - x0, y1 - y0, -x0, -y0


def camera_axes(camera) -> dict[str, tuple[float, float, float]]:
    """Each world axis (``"x"``, ``"y"``, ``"z"``) as (right, up, forward) components in the
    camera's frame: image x along forward x up, image up = right x forward."""
    position = np.asarray(camera.position, dtype=np.float64)
    forward = np.asarray(camera.look_at, dtype=np.float64) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return {name: (float(right[i]), float(up[i]), float(forward[i])) for i, name in enumerate("xyz")}


def _title(name: str | None, units: str | None) -> str | None:
    if name and units:
        return f"{name} ({units})"
    return name or units or None


class Annotation:
    """The labels of frames of ``width`` x ``height``: ``colorbar`` (over ``value_range``
    through ``transfer_function``, titled with ``name`` and ``units`` when given), ``label``
    (the step, and its date from ``dates`` or ``times[t]`` when given) and ``axes`` (the triad, projected with the
    camera given to :meth:`draw`). The label's box is made wide enough for every step of a
    series of ``steps`` steps (default: that of ``times``, else 10000) so that it stays put
    from frame to frame. :attr:`boxes` holds where each element that fits goes."""

    def __init__(self, width: int, height: int, *, transfer_function=None, value_range=None,
                 colorbar: bool = True, label: bool = True, axes: bool = True,
                 times: Sequence[float] | None = None, steps: int | None = None, name: str | None = None,
                 units: str | None = None, time_units: str | None = None, dates: Sequence[str] | None = None):
        self.width, self.height = int(width), int(height)
        self.times = times
        # "days", or the unit word of "seconds since 2020-01-01" (the label gives offsets).
        self.time_units = time_units.split(" since ")[0] if time_units else None
        # ISO 8601 dates of the steps (a store's ``time_values``): the label shows them in place
        # of offsets, to the minute, or to the day when every one is at midnight.
        self.dates = None if dates is None else _short_dates(dates)
        if self.dates is not None and self.times is None:
            self.times = list(range(len(self.dates)))
        self.steps = len(self.times) if self.times is not None else steps
        self.show_label = label
        self.size = max(9, round(min(self.width, self.height * 1.6) / 28))
        self.face = font(self.size)
        self.stroke = 1
        self.margin = max(3, round(min(self.width, self.height) / 60))
        self.name, self.units = name, units
        self.title = _title(name, units)
        self.boxes: dict[str, Box] = {}
        self._bar = None
        if label:
            self._place("label", self._label_size(), ["top-left", "bottom-left", "top-right", "bottom-right"])
        if colorbar:
            self._place_colorbar(transfer_function, value_range)
        if axes:
            side = max(round(min(self.width, self.height) * 0.22), round(4.5 * self._letter()))
            self._place("axes", (side, side), ["bottom-left", "bottom-right", "top-left", "top-right"])

    @classmethod
    def for_renderer(cls, renderer, *, colorbar: bool = True, label: bool = True, axes: bool = True,
                     times: Sequence[float] | None = None, name: str | None = None,
                     units: str | None = None) -> "Annotation":
        """The labels of ``renderer``'s frames; ``name``, ``units`` and ``times`` default to the
        tree's metadata (``"name"``, ``"units"``) and :attr:`Tree.times`."""
        tree = renderer.tree
        meta = tree.metadata
        width, height = renderer.size
        dates = meta.get("time_values") if times is None else None
        if dates is not None and len(dates) != tree.steps:
            dates = None
        return cls(width, height, transfer_function=renderer.transfer_function, value_range=tree.value_range,
                   colorbar=colorbar, label=label, axes=axes, times=times if times is not None else tree.times,
                   steps=tree.steps,
                   name=name if name is not None else (meta.get("long_name") or meta.get("name")),
                   units=units if units is not None else meta.get("units"), time_units=meta.get("time_units"),
                   dates=dates)

    # -- layout -----------------------------------------------------------------------------
    def _label_text(self, t: int) -> str:
        text = f"step {t}"
        if self.dates is not None:
            text += f", {self.dates[t]}"
        elif self.times is not None:
            text += f", t = {float(self.times[t]):.4g}" + (f" {self.time_units}" if self.time_units else "")
        return text

    def _label_size(self) -> tuple[int, int]:
        # Wide enough for every step of the series: the box must not change between frames.
        # Every digit drawn as the widest one ("8") stands for every step of as many digits.
        steps = self.steps or 10**4
        texts = [self._label_text(t) for t in range(steps)] if self.times is not None else [self._label_text(steps - 1)]
        sizes = [_text_size("".join("8" if c.isdigit() else c for c in s), self.face, self.stroke) for s in texts]
        return max(s[0] for s in sizes), max(s[1] for s in sizes)

    def _corner(self, where: str, w: int, h: int) -> Box:
        m, W, H = self.margin, self.width, self.height
        x0 = m if where.endswith("left") else W - m - w
        if where.startswith("top"):
            y0 = m
        elif where.startswith("bottom"):
            y0 = H - m - h
        else:  # middle
            y0 = (H - h) // 2
        return Box(x0, y0, x0 + w, y0 + h)

    def _free(self, box: Box) -> bool:
        return box.inside(self.width, self.height) and not any(box.intersects(b) for b in self.boxes.values())

    def _place(self, key: str, size: tuple[int, int], corners: list[str]) -> bool:
        for where in corners:
            box = self._corner(where, *size)
            if self._free(box):
                self.boxes[key] = box
                return True
        return False

    def _title_options(self) -> list[tuple[str, ...]]:
        """The colour bar's title as one line, as two (name over units), or none, each kept
        only if no wider than a third of the frame."""
        options = [(self.title,)] if self.title else []
        if self.name and self.units:
            options.append((self.name, f"({self.units})"))
        if self.title:  # the words wrapped to lines of a third of the frame
            lines: list[str] = []
            for word in self.title.split():
                joined = f"{lines[-1]} {word}" if lines else word
                if lines and _text_size(joined, self.face, self.stroke)[0] <= self.width / 3:
                    lines[-1] = joined
                else:
                    lines.append(word)
            if len(lines) <= 3:
                options.append(tuple(lines))
        fits = [lines for lines in options
                if max(_text_size(s, self.face, self.stroke)[0] for s in lines) <= self.width / 3]
        return fits + [()]

    def _place_colorbar(self, tf, value_range) -> None:
        if tf is None:
            return
        if tf.range is None and value_range is None:
            raise ParameterError("colorbar: the transfer function has no range; give value_range (the data's)")
        lo, hi = tf.range if tf.range is not None else value_range
        if not hi > lo:
            hi = lo + 1.0
        ticks = (f"{hi:.3g}", f"{lo:.3g}")
        tick_w = max(_text_size(s, self.face, self.stroke)[0] for s in ticks)
        tick_h = max(_text_size(s, self.face, self.stroke)[1] for s in ticks)
        bar_w = max(4, round(self.width / 40))
        gap = 3
        for title in self._title_options():  # a shorter bar before no title
            line_h = max((_text_size(s, self.face, self.stroke)[1] for s in title), default=0)
            title_w = max((_text_size(s, self.face, self.stroke)[0] for s in title), default=0)
            title_h = len(title) * (line_h + gap)
            for bar_fraction in (0.4, 0.28, 0.18):
                bar_h = max(tick_h * 2 + 2, round(self.height * bar_fraction))
                # The bar in its outline, the tick values beside it, top and bottom aligned.
                w = max(tick_w + gap + bar_w + 2, title_w)
                h = title_h + bar_h + 2
                if self._place("colorbar", (w, h), ["middle-right", "top-right", "bottom-right"]):
                    values = np.linspace(1.0, 0.0, bar_h)  # top = high
                    values = lo * (hi / lo) ** values if tf.scale == "log" and lo > 0 else lo + (hi - lo) * values
                    colours = np.clip(np.rint(tf.colors(values, (lo, hi)) * 255), 0, 255).astype(np.uint8)
                    self._bar = {"strip": np.repeat(colours[:, None, :], bar_w, axis=1), "ticks": ticks,
                                 "title": title, "line_h": line_h, "gap": gap}
                    return

    # -- drawing ----------------------------------------------------------------------------
    def _text(self, draw, xy, text: str, fill=WHITE) -> None:
        _, _, dx, dy = _text_size(text, self.face, self.stroke)
        draw.text((xy[0] + dx, xy[1] + dy), text, font=self.face, anchor="la", fill=fill,
                  stroke_width=self.stroke, stroke_fill=(0, 0, 0))

    def _patch(self, key: str):
        from PIL import Image, ImageDraw

        box = self.boxes[key]
        patch = Image.new("RGBA", (box.width, box.height), (0, 0, 0, 0))
        return patch, ImageDraw.Draw(patch)

    def _draw_label(self, t: int):
        patch, draw = self._patch("label")
        self._text(draw, (0, 0), self._label_text(t))
        return patch

    def _draw_colorbar(self):
        from PIL import Image

        patch, draw = self._patch("colorbar")
        b, box = self._bar, self.boxes["colorbar"]
        strip = b["strip"]
        step = b["line_h"] + b["gap"]
        for i, line in enumerate(b["title"]):
            self._text(draw, (box.width - _text_size(line, self.face, self.stroke)[0], i * step), line)
        top = len(b["title"]) * step
        x = box.width - 1 - strip.shape[1]
        patch.paste(Image.fromarray(strip).convert("RGBA"), (x, top + 1))
        draw.rectangle((x - 1, top, x + strip.shape[1], top + strip.shape[0] + 1), outline=WHITE)
        hi, lo = b["ticks"]
        for text, y_of in ((hi, lambda h: top), (lo, lambda h: top + strip.shape[0] + 2 - h)):
            w, h, _, _ = _text_size(text, self.face, self.stroke)
            self._text(draw, (x - 1 - b["gap"] - w, y_of(h)), text)
        return patch

    def _letter(self) -> int:
        return max(max(_text_size(a, self.face, self.stroke)[:2]) for a in "xyz")

    def _draw_axes(self, camera):
        patch, draw = self._patch("axes")
        side = self.boxes["axes"].width
        letter = self._letter()
        centre = (side - 1) / 2.0
        length = side / 2.0 - 1.2 * letter - 1
        line = max(1, round(side / 24))
        frame = camera_axes(camera)
        # Farthest from the viewer first, so that nearer arrows are drawn over it.
        for name in sorted(frame, key=lambda k: -frame[k][2]):
            right, up, _ = frame[name]
            dx, dy = right * length, -up * length  # screen y points down
            tip = (centre + dx, centre + dy)
            colour = AXIS_COLOURS[name] + (255,)
            draw.line((centre, centre, tip[0], tip[1]), fill=colour, width=line)
            reach = math.hypot(dx, dy)
            if reach > 2 * line + 2:
                ux, uy = dx / reach, dy / reach
                head = min(reach / 2, max(3.0, side / 9))
                wing = head * 0.5
                base = (tip[0] - ux * head, tip[1] - uy * head)
                draw.polygon([tip, (base[0] - uy * wing, base[1] + ux * wing), (base[0] + uy * wing, base[1] - ux * wing)],
                             fill=colour)
                lx, ly = centre + ux * (reach + letter * 0.65), centre + uy * (reach + letter * 0.65)
            else:
                draw.ellipse((centre - 2 * line, centre - 2 * line, centre + 2 * line, centre + 2 * line), fill=colour)
                lx, ly = centre + letter * 0.7, centre - letter * 0.7
            w, h, _, _ = _text_size(name, self.face, self.stroke)
            self._text(draw, (round(lx - w / 2), round(ly - h / 2)), name, fill=AXIS_COLOURS[name])
        return patch

    def draw(self, rgb: np.ndarray, t: int, camera=None) -> np.ndarray:
        """``rgb`` ((height, width, 3) uint8) with the labels of step ``t`` drawn in; the triad
        needs the frame's ``camera`` (left out without one)."""
        if not self.boxes:
            return rgb
        from PIL import Image

        image = Image.fromarray(np.ascontiguousarray(rgb)).convert("RGBA")
        patches = []
        if "label" in self.boxes:
            patches.append(("label", self._draw_label(t)))
        if "colorbar" in self.boxes:
            patches.append(("colorbar", self._draw_colorbar()))
        if "axes" in self.boxes and camera is not None:
            patches.append(("axes", self._draw_axes(camera)))
        for key, patch in patches:
            box = self.boxes[key]
            image.alpha_composite(patch, (box.x0, box.y0))
        return np.asarray(image.convert("RGB"))


def burn_in(frame, renderer, *, colorbar: bool = True, label: bool = True, axes: bool = True,
            times: Sequence[float] | None = None, name: str | None = None, units: str | None = None) -> np.ndarray:
    """``frame`` over its background as 8-bit RGB with the colour bar, step label and axes
    triad of ``renderer`` (its transfer function, tree and camera) drawn in, at the frame's own
    size; ``name``, ``units`` and ``times`` default to the tree's."""
    labels = Annotation.for_renderer(renderer, colorbar=colorbar, label=label, axes=axes, times=times,
                                     name=name, units=units)
    return labels.draw(frame.to_uint8(), frame.t, renderer.camera)


def text_strip(texts: Sequence[tuple[float, str]], width: int, height: int) -> np.ndarray:
    """White text centred at fractions of the width (``(0.25, "left"), (0.75, "right")``), on
    black, as (height, width, 3) uint8."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, height), (0, 0, 0))
    draw = ImageDraw.Draw(image)
    face = font(max(8, round(min(height * 0.55, width / 48))))
    for x, text in texts:
        draw.text((x * width, height / 2), text, font=face, anchor="mm", fill=WHITE)
    return np.asarray(image)


def _short_dates(dates: Sequence[str]) -> list[str]:
    """ISO 8601 dates to the day when every one is at midnight ("2000-01-21"), else to the
    minute ("2000-01-21 06:00"), or to the second when any has seconds ("06:00:10")."""
    split = [(day, clock[:8] or "00:00:00") for day, _, clock in (str(d).partition("T") for d in dates)]
    if all(clock == "00:00:00" for _, clock in split):
        return [day for day, _ in split]
    seconds = any(not clock.endswith(":00") and len(clock) == 8 for _, clock in split)
    return [f"{day} {clock if seconds else clock[:5]}" for day, clock in split]
