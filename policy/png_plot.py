"""Tiny PNG charts with Pillow (matplotlib is not a dependency): grouped bars and histograms for the docs.

Pillow comes with the server's dependencies (viser); it is imported only
when a chart is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

WIDTH, HEIGHT = 720, 400  # the chart; the legend is a band below it, one line per series
MARGIN = {"left": 60, "right": 20, "top": 40, "bottom": 60}
LEGEND_LINE = 16
COLOURS = ((90, 90, 90), (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40))


def _canvas(title: str, series: int):
    from PIL import Image, ImageDraw, ImageFont

    # the legend under the axis labels: long series names never cover a bar
    image = Image.new("RGB", (WIDTH, HEIGHT + LEGEND_LINE * series), "white")
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=13)
    draw.text((MARGIN["left"], 10), title, fill="black", font=ImageFont.load_default(size=16))
    return image, draw, font


def _frame(draw, font, y_min: float, y_max: float, y_label: str, ticks: int = 5) -> tuple[int, int, int, int]:
    left, top = MARGIN["left"], MARGIN["top"]
    right, bottom = WIDTH - MARGIN["right"], HEIGHT - MARGIN["bottom"]
    draw.line([(left, top), (left, bottom), (right, bottom)], fill="black")
    for i in range(ticks + 1):
        value = y_min + (y_max - y_min) * i / ticks
        y = bottom - (bottom - top) * i / ticks
        draw.line([(left - 4, y), (left, y)], fill="black")
        draw.line([(left + 1, y), (right, y)], fill=(230, 230, 230))
        draw.text((4, y - 7), f"{value:g}", fill="black", font=font)
    draw.text((4, top - 18), y_label, fill="black", font=font)
    return left, top, right, bottom


def grouped_bars(
    path: str | Path,
    title: str,
    groups: Sequence[str],
    series: dict[str, Sequence[float | None]],
    y_label: str = "%",
    y_max: float = 100.0,
) -> Path:
    """One cluster per group, one bar per series (None = no bar)."""
    image, draw, font = _canvas(title, len(series))
    left, top, right, bottom = _frame(draw, font, 0.0, y_max, y_label)
    slot = (right - left) / max(len(groups), 1)
    bar = slot * 0.8 / max(len(series), 1)
    for g, name in enumerate(groups):
        x0 = left + g * slot + slot * 0.1
        for s, values in enumerate(series.values()):
            value = values[g]
            if value is None:
                continue
            y = bottom - (bottom - top) * min(value, y_max) / y_max
            draw.rectangle([x0 + s * bar, y, x0 + (s + 1) * bar - 2, bottom], fill=COLOURS[s % len(COLOURS)])
            draw.text((x0 + s * bar, y - 14), f"{value:.0f}", fill="black", font=font)
        draw.text((x0, bottom + 6), name, fill="black", font=font)
    _legend(draw, font, list(series))
    return _save(image, path)


def histograms(
    path: str | Path, title: str, samples: dict[str, Sequence[float]], bins: Sequence[float], x_label: str
) -> Path:
    """Step-free overlaid histograms (share of each series per bin, in %)."""
    import numpy as np

    edges = np.asarray(bins, float)
    shares = {}
    for name, values in samples.items():
        v = np.clip(np.asarray(values, float), edges[0], edges[-1] - 1e-9)
        counts = np.histogram(v, edges)[0]
        shares[name] = 100.0 * counts / max(counts.sum(), 1)
    y_max = max([10.0] + [float(s.max()) for s in shares.values() if len(s)])
    y_max = float(np.ceil(y_max / 10.0) * 10.0)
    image, draw, font = _canvas(title, len(shares))
    left, top, right, bottom = _frame(draw, font, 0.0, y_max, "% of decisions")
    width = (right - left) / (len(edges) - 1)
    bar = width * 0.85 / max(len(shares), 1)
    for s, share in enumerate(shares.values()):
        for b, value in enumerate(share):
            x0 = left + b * width + s * bar
            y = bottom - (bottom - top) * value / y_max
            draw.rectangle([x0, y, x0 + bar - 1, bottom], fill=COLOURS[(s + 1) % len(COLOURS)])
    for b in range(0, len(edges), max(1, len(edges) // 10)):
        x = left + b * width
        draw.line([(x, bottom), (x, bottom + 4)], fill="black")
        draw.text((x - 8, bottom + 6), f"{edges[b]:g}", fill="black", font=font)
    draw.text((right - 200, bottom + 24), x_label, fill="black", font=font)
    _legend(draw, font, list(shares), offset=1)
    return _save(image, path)


def _legend(draw, font, names: list[str], offset: int = 0) -> None:
    x = MARGIN["left"]
    for i, name in enumerate(names):
        y = HEIGHT - 4 + LEGEND_LINE * i
        draw.rectangle([x, y, x + 10, y + 10], fill=COLOURS[(i + offset) % len(COLOURS)])
        draw.text((x + 16, y - 2), name, fill="black", font=font)


def _save(image, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out, format="PNG", optimize=True)
    return out
