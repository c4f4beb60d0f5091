"""What a training video's frame shows besides the 3-D scene: the read-out, labels with
leader lines, a scale bar, the clinician's dilation gauge and an inset cervicograph.

All of it is drawn with Pillow into the rendered image, from the run's own columns (the
dilation at the frame's time, the curve up to it) and from points the renderer projects
(the labels' anchors, the scale at the section). Layout choices: docs/rendering.md.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from cervixmj.trajectory import Trajectory

GAUGE_CM = tuple(range(1, 11))  # the gauge's circles, 1-10 cm across
WHITE, DIM = (255, 255, 255, 255), (200, 205, 215, 255)
PANEL = (0, 0, 0, 150)
MARK = (250, 200, 70, 255)  # the current opening, the curve's head, the timeline


@dataclasses.dataclass(frozen=True)
class Label:
    """A text at ``text_xy`` (pixels, its left end, vertically centred) with a leader line
    to ``anchor_xy``."""

    text: str
    anchor_xy: tuple[float, float]
    text_xy: tuple[float, float]


class _Glyphs:
    """One font's strings laid out from glyphs each rendered once, composited as Pillow's
    FreeType renderer composites them: pen positions in 1/64 pixel (advances plus the
    font's kerning) rounded to the pixel, each glyph blended *over* those before it. The
    read-out's strings change every frame; FreeType took about a millisecond for each of
    them, this a tenth of that, for the same pixels
    (tests/test_render.py)."""

    def __init__(self, font: ImageFont.FreeTypeFont):
        self.font = font
        self._glyph: dict[str, tuple[np.ndarray, int, int] | None] = {}
        self._steps: dict[str, int] = {}  # pen advance (1/64 px) from a pair's first to second
        self._words: dict[tuple[str, int], tuple[np.ndarray, int, int]] = {}
        # How far the baseline lies below the top anchor ("la") of a line.
        self.ascent = font.getbbox("H", anchor="la")[1] - font.getbbox("H", anchor="ls")[1]

    def _length64(self, text: str) -> int:
        return round(self.font.getlength(text) * 64)

    def glyph(self, ch: str) -> tuple[np.ndarray, int, int] | None:
        """The glyph's coverage and its top-left corner from the pen on the baseline."""
        if ch not in self._glyph:
            size = 4 * int(self.font.size) + 8
            im = Image.new("L", (size, size))
            origin = size // 4
            ImageDraw.Draw(im).text((origin, 3 * origin), ch, font=self.font, fill=255,
                                    anchor="ls")
            box = im.getbbox()
            self._glyph[ch] = None if box is None else (
                np.asarray(im.crop(box)), box[0] - origin, box[1] - 3 * origin)
        return self._glyph[ch]

    def pens(self, text: str) -> list[int]:
        """Each character's pen position (1/64 px) from the string's start: the advance
        from one character to the next is its own plus the pair's kerning."""
        pens, pen, steps = [0] * len(text), 0, self._steps
        for n in range(1, len(text)):
            pair = text[n - 1:n + 1]
            step = steps.get(pair)
            if step is None:
                step = steps[pair] = self._length64(pair) - self._length64(pair[1])
            pen += step
            pens[n] = pen
        return pens

    def mask(self, text: str, top_anchor: bool) -> tuple[Image.Image, int, int]:
        """The string's coverage and its top-left corner from the anchor (the left end of
        the line's top, "la", or of its baseline, "ls"). Words recur (labels, units) where
        the numbers between them do not: each word is composed once per pen phase."""
        pens = self.pens(text)
        pieces = []
        for match in re.finditer(r"\S+", text):
            pen = pens[match.start()]
            key = (match.group(), pen & 63)
            if key not in self._words:
                phase, glyphs = pen & 63, []
                for ch, p in zip(match.group(), pens[match.start():match.end()]):
                    g = self.glyph(ch)
                    if g is not None:
                        glyphs.append((g[0], ((phase + p - pen + 32) >> 6) + g[1], g[2]))
                self._words[key] = _composite(glyphs)
            word, x, y = self._words[key]
            if word.size:
                pieces.append((word, (pen >> 6) + x, y))
        out, x0, y0 = _composite(pieces)
        if not out.size:
            return Image.new("L", (1, 1)), 0, 0
        return Image.fromarray(out, "L"), x0, y0 + (self.ascent if top_anchor else 0)


def _composite(pieces: list[tuple[np.ndarray, int, int]]) -> tuple[np.ndarray, int, int]:
    """Coverage masks at (x, y), left to right, each blended over those before it as
    Pillow's text renderer does; the result and its top-left corner."""
    if not pieces:
        return np.zeros((0, 0), dtype=np.uint8), 0, 0
    x0 = min(x for _, x, _ in pieces)
    y0 = min(y for _, _, y in pieces)
    out = np.zeros((max(y + g.shape[0] for g, _, y in pieces) - y0,
                    max(x + g.shape[1] for g, x, _ in pieces) - x0), dtype=np.uint8)
    right = x0  # how far the masks so far reach: one starting left of it may overlap them
    for g, x, y in pieces:
        target = out[y - y0:y - y0 + g.shape[0], x - x0:x - x0 + g.shape[1]]
        if x >= right:
            target[...] = g
        else:
            t, src = target.astype(np.int32), g.astype(np.int32)
            tmp = t * (255 - src) + 128  # Pillow's MULDIV255: t (255 - src) / 255
            over = np.minimum(src + (((tmp >> 8) + tmp) >> 8), 255)
            target[...] = np.where(src == 0, t, np.where(t > 0, over, src))
        right = max(right, x + g.shape[1])
    return out, x0, y0


class _Texts:
    """Each string's coverage mask, rendered once and pasted in its colour: FreeType takes
    about a millisecond a string here, and most of a frame's strings recur (the labels, the
    scale, the clock between minutes)."""

    LIMIT = 4096  # masks kept (a few kB each); a video needs a few thousand at most

    def __init__(self) -> None:
        self._masks: dict[tuple, tuple[Image.Image, int, int]] = {}
        self._glyphs: dict[int, _Glyphs] = {}  # by the font's id (the fonts outlive this)

    def mask(self, text: str, font: ImageFont.ImageFont, anchor: str
             ) -> tuple[Image.Image, int, int]:
        """The string's mask and its top-left corner relative to the anchor point."""
        key = (text, id(font), anchor)
        hit = self._masks.get(key)
        if hit is not None:
            return hit
        if anchor in ("la", "ls"):  # (the read-out's: from cached glyphs)
            if id(font) not in self._glyphs:
                self._glyphs[id(font)] = _Glyphs(font)
            hit = self._glyphs[id(font)].mask(text, anchor == "la")
        else:
            left, top, right, bottom = font.getbbox(text, anchor=anchor)
            im = Image.new("L", (max(int(right - left), 1), max(int(bottom - top), 1)))
            ImageDraw.Draw(im).text((-left, -top), text, font=font, fill=255, anchor=anchor)
            hit = (im, int(left), int(top))
        if len(self._masks) >= self.LIMIT:
            self._masks.clear()
        self._masks[key] = hit
        return hit

    def draw(self, img: Image.Image, xy: tuple[float, float], text: str,
             font: ImageFont.ImageFont, fill: tuple[int, ...], anchor: str = "la") -> None:
        im, left, top = self.mask(text, font, anchor)
        img.paste(fill[:3], (round(xy[0]) + left, round(xy[1]) + top), im)

    def box(self, xy: tuple[float, float], text: str, font: ImageFont.ImageFont,
            anchor: str = "la") -> tuple[int, int, int, int]:
        """The pixels the string covers when drawn at ``xy``."""
        im, left, top = self.mask(text, font, anchor)
        x0, y0 = round(xy[0]) + left, round(xy[1]) + top
        return x0, y0, x0 + im.width, y0 + im.height


def _font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has one fixed bitmap font
        return ImageFont.load_default()


class Annotator:
    """Draws the 2-D layers of a frame of ``run`` at ``size`` (pixels). What never changes
    (the panels, the gauge's circles, the cervicograph's axes) is drawn once and blended in;
    only what moves is drawn each frame."""

    def __init__(self, run: Trajectory, size: tuple[int, int], gauge: bool, inset: bool):
        self.width, self.height = w, h = size
        self.unit = max(12, w // 48)  # the read-out's font size; all else scales with it
        self.font, self.small = _font(self.unit), _font(max(10, int(self.unit * 0.8)))
        self.pad, self.line = self.unit // 2, int(self.unit * 1.35)
        self.time_s = np.asarray(run["time_s"], dtype=float)
        self.dilation_cm = np.asarray(run["dilation_cm"], dtype=float)
        self.gauge, self.inset = gauge, inset
        # The inset: the top-right corner; the gauge: the bottom right, above the timeline.
        self.inset_box = (int(0.66 * w), self.pad, w - self.pad, self.pad + int(0.27 * h))
        g_left = int(0.48 * w)
        self.gauge_scale = s = (w - self.pad - g_left - 2 * self.pad) / (sum(GAUGE_CM) + 0.4 * 9)
        self.gauge_box = (g_left, h - 3 * self.pad - int(10 * s) - self.line, w - self.pad,
                          h - 2 * self.pad)
        self.gauge_base = self.gauge_box[3] - self.line  # the circles stand on this line
        self.gauge_x, x = [], g_left + self.pad
        for cm in GAUGE_CM:
            self.gauge_x.append(x + cm * s / 2)
            x += cm * s + 0.4 * s
        # The cervicograph's plot area and scales.
        x0, y0, x1, y1 = self.inset_box
        tick = _font_width(self.small, "10")
        self.plot = (x0 + 2 * self.pad + tick, y0 + self.pad + self.line, x1 - 2 * self.pad,
                     y1 - self.pad - self.line)
        self.end_h = self.time_s[-1] / 3600.0 if self.time_s[-1] > 0 else 1.0
        self.layers = self._static_layers()
        self.texts = _Texts()

    def _xy(self, t_h: np.ndarray, cm: np.ndarray) -> np.ndarray:
        left, top, right, bottom = self.plot
        return np.stack([left + (right - left) * np.asarray(t_h) / self.end_h,
                         bottom - (bottom - top) * np.clip(cm, 0, 10) / 10.0], axis=-1)

    def _static_layers(self) -> list[tuple[tuple[int, int], Image.Image]]:
        """(top-left corner, RGBA image) of each fixed panel, pasted through its own alpha."""
        boxes = ([self.gauge_box] if self.gauge else []) + ([self.inset_box] if self.inset else [])
        if not boxes:
            return []
        img = Image.new("RGBA", (self.width, self.height), (0, 0, 0, 0))
        draw = ImageDraw.Draw(img, "RGBA")
        for box in boxes:
            draw.rectangle(box, fill=PANEL)
        if self.gauge:
            s = self.gauge_scale
            for cm, cx in zip(GAUGE_CM, self.gauge_x):
                r = cm * s / 2
                draw.ellipse((cx - r, self.gauge_base - 2 * r, cx + r, self.gauge_base),
                             outline=DIM, width=max(1, self.unit // 12))
                draw.text((cx, self.gauge_base + 2), str(cm), font=self.small, fill=DIM, anchor="mt")
        if self.inset:
            x0, y0, _, _ = self.inset_box
            left, top, right, bottom = self.plot
            draw.text((x0 + self.pad, y0 + self.pad // 2), "Cervicograph", font=self.small, fill=WHITE)
            for cm in (0, 5, 10):
                (_, y), = self._xy(np.zeros(1), np.array([cm]))
                draw.line((left, y, right, y), fill=(255, 255, 255, 60 if cm else 160))
                if cm:  # (0 is where the time axis starts)
                    draw.text((left - self.pad // 2, y), str(cm), font=self.small, fill=DIM,
                              anchor="rm")
            draw.line((left, top, left, bottom), fill=(255, 255, 255, 160))
            for t_h in sorted({0, int(self.end_h)}):
                (x, _), = self._xy(np.array([t_h]), np.zeros(1))
                draw.text((x, bottom + 2), f"{t_h} h", font=self.small, fill=DIM, anchor="mt")
            draw.text((right, top - 2), "cm", font=self.small, fill=DIM, anchor="rb")
        return [((x0, y0), img.crop((x0, y0, x1 + 1, y1 + 1))) for x0, y0, x1, y1 in boxes]

    def draw(self, img: Image.Image, t_s: float, lines: list[str], labels: list[Label],
             px_per_cm: float | None) -> np.ndarray:
        """The frame ``img`` (RGB, drawn into) with the layers, as an (h, w, 3) array."""
        for corner, layer in self.layers:
            img.paste(layer, corner, layer)
        draw = ImageDraw.Draw(img, "RGBA")
        self._readout(img, draw, lines)
        for label in labels:
            self._label(img, draw, label)
        if px_per_cm is not None:
            self._scale_bar(img, draw, px_per_cm)
        dilation = float(np.interp(t_s, self.time_s, self.dilation_cm))
        if self.gauge:
            self._gauge(img, draw, dilation)
        if self.inset:
            self._cervicograph(draw, t_s, dilation)
        end = self.time_s[-1]
        progress = t_s / end if end > 0 else 1.0
        # A thin timeline along the bottom edge: how far into the induction this frame is.
        draw.rectangle((0, self.height - self.pad // 2 - 2, int(progress * self.width), self.height),
                       fill=(240, 200, 90, 220))
        return np.asarray(img)

    def _readout(self, img: Image.Image, draw: ImageDraw.ImageDraw, lines: list[str]) -> None:
        at = [(2 * self.pad, self.pad * 1.5 + n * self.line) for n in range(len(lines))]
        right = max(self.texts.box(xy, text, self.font)[2] for xy, text in zip(at, lines))
        draw.rectangle((self.pad, self.pad, right + self.pad,
                        2 * self.pad + self.line * len(lines)), fill=PANEL)
        for xy, text in zip(at, lines):
            self.texts.draw(img, xy, text, self.font, WHITE)

    def _label(self, img: Image.Image, draw: ImageDraw.ImageDraw, label: Label) -> None:
        (ax, ay), (tx, ty) = label.anchor_xy, label.text_xy
        x0, _, x1, _ = self.texts.box((0, 0), label.text, self.small, "lm")
        w = x1 - x0
        tx = min(max(tx, self.pad), self.width - self.pad - w)  # keep the text in the frame
        half = self.line / 2
        for used, box in ((self.gauge, self.gauge_box), (self.inset, self.inset_box)):
            x0, y0, x1, y1 = box  # off the panels: above the gauge, below the inset
            if used and tx < x1 and tx + w > x0 and ty + half > y0 and ty - half < y1:
                ty = y0 - half - 2 if box is self.gauge_box else y1 + half + 2
        near = tx if abs(tx - ax) < abs(tx + w - ax) else tx + w
        draw.line((ax, ay, near, ty), fill=WHITE, width=max(1, self.unit // 12))
        r = max(2, self.unit // 6)
        draw.ellipse((ax - r, ay - r, ax + r, ay + r), fill=WHITE)
        box = self.texts.box((tx, ty), label.text, self.small, "lm")
        draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=PANEL)
        self.texts.draw(img, (tx, ty), label.text, self.small, WHITE, "lm")

    def _scale_bar(self, img: Image.Image, draw: ImageDraw.ImageDraw, px_per_cm: float) -> None:
        """1 cm (or 5 mm / 2 cm, whichever is closest to 1/8 of the width) at the section."""
        cm = min((0.5, 1.0, 2.0), key=lambda c: abs(c * px_per_cm - self.width / 8))
        x0, y = 2 * self.pad, self.height - 3 * self.pad - self.line // 2
        x1 = x0 + cm * px_per_cm
        thick = max(2, self.unit // 5)
        draw.rectangle((x0 - self.pad, y - self.line - self.pad, x1 + self.pad, y + thick + self.pad),
                       fill=PANEL)
        draw.rectangle((x0, y, x1, y + thick), fill=WHITE)
        for x in (x0, x1):
            draw.line((x, y - thick, x, y + thick), fill=WHITE, width=max(1, thick // 2))
        text = f"{cm:g} cm" if cm >= 1 else f"{10 * cm:g} mm"
        self.texts.draw(img, ((x0 + x1) / 2, y - self.pad // 2), text, self.small, WHITE, "mb")

    def _gauge(self, img: Image.Image, draw: ImageDraw.ImageDraw, dilation_cm: float) -> None:
        """The current opening over the circles 1-10 cm: a disc of its own width at the
        gauge's scale, sliding along the row between the circles it lies between."""
        s, base = self.gauge_scale, self.gauge_base
        d = min(max(dilation_cm, 0.0), GAUGE_CM[-1])
        first = self.gauge_x[0]
        cx = float(np.interp(d, GAUGE_CM, self.gauge_x)) if d >= 1 else first - (1 - d) * s / 2
        r = d * s / 2
        if r >= 0.5:
            draw.ellipse((cx - r, base - 2 * r, cx + r, base), fill=(250, 200, 70, 170),
                         outline=MARK, width=max(1, self.unit // 8))
        x0, y0, _, _ = self.gauge_box
        self.texts.draw(img, (x0 + self.pad, y0 + self.pad // 2), f"Opening {dilation_cm:4.2f} cm",
                        self.small, MARK)

    def _cervicograph(self, draw: ImageDraw.ImageDraw, t_s: float, dilation_cm: float) -> None:
        """Dilation against time, 0-10 cm over the whole run, drawn up to this frame."""
        shown = self.time_s <= t_s
        t_h = np.append(self.time_s[shown], t_s) / 3600.0
        pts = self._xy(t_h, np.append(self.dilation_cm[shown], dilation_cm))
        if len(pts) > 1:
            draw.line(pts.ravel().tolist(), fill=MARK, width=max(2, self.unit // 8))
        hx, hy = pts[-1]
        r = max(2, self.unit // 5)
        draw.ellipse((hx - r, hy - r, hx + r, hy + r), fill=MARK)


def _font_width(font: ImageFont.ImageFont, text: str) -> float:
    return ImageDraw.Draw(Image.new("L", (1, 1))).textlength(text, font=font)


def px_per_cm_at(depth_m: float, fovy_deg: float, height: int) -> float:
    """Pixels per centimetre in a plane ``depth_m`` in front of a perspective camera."""
    return 0.01 * 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0) / depth_m
