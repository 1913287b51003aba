"""Writes the example G-code files next to this script (they are shipped; rerun after editing):

* tower.gcode: a square tower, 30 mm side, 3 perimeter layers of 2.5 mm (a large-nozzle printer, so that
  a bead is about one grid cell in scenes/3d_printing.toml, which scales the print by 5).
* mpm_letters.gcode: the outlines of the letters "MPM" (DejaVu Sans Bold via matplotlib's TextPath),
  2 layers.

Both use what slicers write: absolute positioning, absolute extrusion reset by G92 E0 at every layer,
travel moves with G0 and a retraction before each travel. E per millimetre of path is the bead's
cross-section (layer height x bead width) over the filament's (1.75 mm).

    python3 scenes/gcode/make_examples.py
"""
from __future__ import annotations

import math
from pathlib import Path

FILAMENT_AREA = math.pi * 1.75**2 / 4  # mm^2
PRINT_FEED, TRAVEL_FEED = 1800, 6000  # mm/min
RETRACT = 1.0  # mm of filament


class Writer:
    def __init__(self, title: str, layer_height: float, bead_width: float):
        self.lines = [f"; {title}", "; written by scenes/gcode/make_examples.py", "G21 ; millimetres",
                      "G90 ; absolute positioning", "M82 ; absolute extrusion", "M104 S210 ; (accepted, no effect in rheompm: the emitter sets the temperature)"]
        self.e_per_mm = layer_height * bead_width / FILAMENT_AREA
        self.layer_height = layer_height
        self.x = self.y = 0.0
        self.e = 0.0

    def layer(self, n: int) -> None:
        self.lines += [f"; layer {n}", f"G0 F{TRAVEL_FEED} Z{n * self.layer_height:.3f}", "G92 E0"]
        self.e = 0.0

    def travel(self, x: float, y: float) -> None:
        self.lines.append(f"G1 F{PRINT_FEED * 2} E{self.e - RETRACT:.5f} ; retract")
        self.lines.append(f"G0 F{TRAVEL_FEED} X{x:.3f} Y{y:.3f}")
        self.lines.append(f"G1 F{PRINT_FEED * 2} E{self.e:.5f} ; unretract")
        self.x, self.y = x, y

    def extrude(self, x: float, y: float) -> None:
        self.e += self.e_per_mm * math.hypot(x - self.x, y - self.y)
        self.lines.append(f"G1 F{PRINT_FEED} X{x:.3f} Y{y:.3f} E{self.e:.5f}")
        self.x, self.y = x, y

    def loop(self, points) -> None:
        self.travel(*points[0])
        for p in list(points[1:]) + [points[0]]:
            self.extrude(*p)

    def text(self) -> str:
        return "\n".join(self.lines + ["M104 S0", "; end", ""])


def tower(layers: int = 3, side: float = 30.0) -> str:
    w = Writer(f"square tower, {side:g} mm side, {layers} layers", layer_height=2.5, bead_width=2.5)
    corners = [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)]
    for n in range(1, layers + 1):
        w.layer(n)
        w.loop(corners)
    return w.text()


def letter_outlines(text: str, height: float) -> list[list[tuple[float, float]]]:
    """Closed outline polygons (mm) of ``text`` set in DejaVu Sans Bold, cap height about ``height``."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextPath

    path = TextPath((0.0, 0.0), text, size=height / 0.73, prop=FontProperties(family="DejaVu Sans", weight="bold"))
    polygons = []
    for poly in path.to_polygons(closed_only=True):
        pts = [(float(x), float(y)) for x, y in poly[:-1]]  # the last point repeats the first
        # drop points closer than 0.5 mm to the previous: the curves' fine segments are below the bead size
        kept = [pts[0]]
        for p in pts[1:]:
            if math.dist(p, kept[-1]) >= 0.5:
                kept.append(p)
        if len(kept) >= 3:
            polygons.append(kept)
    return polygons


def letters(text: str = "MPM", layers: int = 2, height: float = 20.0) -> str:
    w = Writer(f"outlines of {text!r}, {height:g} mm high, {layers} layers", layer_height=1.25, bead_width=1.25)
    outlines = letter_outlines(text, height)
    for n in range(1, layers + 1):
        w.layer(n)
        for poly in outlines:
            w.loop(poly)
    return w.text()


def main() -> None:
    here = Path(__file__).resolve().parent
    for name, text in (("tower.gcode", tower()), ("mpm_letters.gcode", letters())):
        (here / name).write_text(text)
        print(f"wrote {here / name}")


if __name__ == "__main__":
    main()
