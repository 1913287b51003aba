"""A small G-code reader: the subset a slicer's print moves use, turned into a time-parameterized
toolpath (docs/printing.md).

Understood: G0/G1 with X Y Z E F (G0 is a move like G1), G90/G91 absolute/relative positioning (G90
also sets absolute extrusion, as in Marlin), M82/M83 absolute/relative extrusion, G92 (set the position
of the named axes, E included; no axis: all zero), G20/G21 inches/millimetres, comments after ``;`` and
in ``( )``, ``N`` line numbers and ``*`` checksums. A line with axis words and no command repeats the
last G0/G1 (modal motion). The temperature and fan commands slicers put in every file (M104/M109 nozzle,
M140/M190 bed temperature, M106/M107 fan) are accepted and do nothing: the nozzle's temperature is the
emitter's `temperature` field, in the scene's own temperature units. Every other command (G28, G2/G3
arcs, T0, ...) is ignored and counted.

Feed rate F is in units per minute. Extrusion: E is filament length; what leaves the nozzle is the
filament pushed past the furthest point reached so far, so a retraction (E decreasing) emits nothing
and the following un-retraction only refills the nozzle.
"""
from __future__ import annotations

import functools
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..io.input_file import file_version

_MM = 1e-3
_INCH = 25.4e-3
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)")
_AXES = "XYZ"
#: Accepted without effect (see the module docstring).
NO_OPS = frozenset({"M104", "M109", "M140", "M190", "M106", "M107"})
_COMMANDS = "GMT"  # letters that name a command; the others are its parameters
_MESSAGE = re.compile(r"(?:N\d+\s*)?(M11[78])\b", re.IGNORECASE)


@dataclass(frozen=True)
class Segment:
    """One move of the toolpath, in the printer's frame: metres, seconds, m^3 of extruded material."""

    start: np.ndarray
    end: np.ndarray
    t0: float
    t1: float
    volume: float
    line: int

    @property
    def duration(self) -> float:
        return self.t1 - self.t0


@dataclass(frozen=True)
class Toolpath:
    """The nozzle's path as knots: position and extruded filament length are linear in time between
    knots. Knot 0 is the printer origin at t = 0 (the position before the first move)."""

    source: str
    times: np.ndarray  # (K+1,) s
    positions: np.ndarray  # (K+1, 3) m, printer frame (Z up)
    filament: np.ndarray  # (K+1,) m of filament extruded since the start, nondecreasing
    lines: np.ndarray  # (K,) source line of each move
    ignored: tuple  # ((command, count), ...) of the commands this reader does not understand

    def segments(self, filament_diameter: float) -> list[Segment]:
        area = math.pi * filament_diameter**2 / 4
        return [Segment(self.positions[k], self.positions[k + 1], float(self.times[k]), float(self.times[k + 1]),
                        float(area * (self.filament[k + 1] - self.filament[k])), int(self.lines[k]))
                for k in range(len(self.lines))]

    def extruded_volume(self, filament_diameter: float) -> float:
        return math.pi * filament_diameter**2 / 4 * float(self.filament[-1])

    @property
    def layers(self) -> tuple[float, ...]:
        """Z [m] of each layer, in print order: the heights at which material was extruded."""
        z = self.positions[1:, 2][np.diff(self.filament) > 0]
        out: list[float] = []
        for value in z:
            if not out or value != out[-1]:
                out.append(float(value))
        return tuple(out)

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def read_gcode(path: str | os.PathLike) -> Toolpath:
    """Parse a G-code file (cached per file version). Raises InputError naming file:line."""
    return _read(*file_version(path))


@functools.lru_cache(maxsize=16)
def _read(path: str, size: int, mtime_ns: int) -> Toolpath:
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise InputError(f"{path}: {err.strerror}") from None
    return parse_gcode(text, path)


def _words(line: str, where: str) -> list[tuple[str, float]]:
    """(letter, value) of each word of a comment-free line."""
    words, i = [], 0
    while i < len(line):
        if line[i].isspace():
            i += 1
            continue
        letter = line[i].upper()
        if not letter.isalpha():
            raise InputError(f"{where}: unexpected {line[i]!r} (a G-code word is a letter and a number)")
        match = _NUMBER.match(line, i + 1)
        end = match.end() if match else i + 1
        if not match or (end < len(line) and not (line[end].isspace() or line[end].isalpha())):
            bad = re.match(r"\S*", line[i:]).group(0)
            raise InputError(f"{where}: malformed number in {bad!r}")
        words.append((letter, float(match.group(0))))
        i = end
    return words


def _strip_comments(line: str, where: str) -> str:
    line = line.split(";", 1)[0]
    while "(" in line:
        start = line.index("(")
        stop = line.find(")", start)
        if stop < 0:
            raise InputError(f"{where}: unclosed '(' comment")
        line = line[:start] + " " + line[stop + 1:]
    return line.split("*", 1)[0]  # a checksum ends the line


def parse_gcode(text: str, source: str = "<gcode>") -> Toolpath:
    unit = _MM
    absolute_xyz, absolute_e = True, True
    pos = np.zeros(3)  # machine position [m]
    shift = np.zeros(3)  # machine minus file coordinates, set by G92 [m]
    e_pos = 0.0  # E axis as the file counts it [m]
    pushed = furthest = 0.0  # filament pushed in total [m], and its furthest value so far
    feed = None  # [m/s]
    motion = None
    times, positions, filament, lines = [0.0], [pos.copy()], [0.0], []
    ignored: dict[str, int] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        where = f"{source}:{number}"
        line = _strip_comments(raw, where).strip()
        if not line or line == "%":
            continue
        message = _MESSAGE.match(line)
        if message:  # M117/M118 carry free text, not words
            ignored[message.group(1).upper()] = ignored.get(message.group(1).upper(), 0) + 1
            continue
        words = [w for w in _words(line, where) if w[0] != "N"]
        commands = [f"{letter}{value:g}" for letter, value in words if letter in _COMMANDS]
        params = {letter: value for letter, value in words if letter not in _COMMANDS}
        if not commands and motion is not None and any(a in params for a in _AXES + "E"):
            commands = [motion]
        for command in commands:
            if command in ("G0", "G1"):
                motion = command
                if "F" in params:
                    if not params["F"] > 0:
                        raise InputError(f"{where}: feed rate F = {params['F']:g} must be > 0")
                    feed = params["F"] * unit / 60.0
                target = pos.copy()
                for a, axis in enumerate(_AXES):
                    if axis in params:
                        target[a] = params[axis] * unit + (shift[a] if absolute_xyz else pos[a])
                de = 0.0
                if "E" in params:
                    de = params["E"] * unit - (e_pos if absolute_e else 0.0)
                    e_pos += de
                length = float(np.linalg.norm(target - pos))
                if length == 0.0 and de == 0.0:
                    continue  # sets F only
                if feed is None:
                    raise InputError(f"{where}: {command} move before any feed rate F was set")
                pushed += de
                extruded = max(0.0, pushed - furthest)
                furthest = max(furthest, pushed)
                # A move without XYZ motion moves the E axis alone at the feed rate (firmware convention).
                duration = (length if length > 0 else abs(de)) / feed
                pos = target
                times.append(times[-1] + duration)
                positions.append(pos.copy())
                filament.append(filament[-1] + extruded)
                lines.append(number)
            elif command in ("G90", "G91"):
                absolute_xyz = absolute_e = command == "G90"
            elif command in ("M82", "M83"):
                absolute_e = command == "M82"
            elif command == "G92":
                named = [a for a in _AXES + "E" if a in params] or list(_AXES + "E")
                for a, axis in enumerate(_AXES):
                    if axis in named:
                        shift[a] = pos[a] - params.get(axis, 0.0) * unit
                if "E" in named:
                    e_pos = params.get("E", 0.0) * unit
            elif command in ("G20", "G21"):
                unit = _INCH if command == "G20" else _MM
            elif command in NO_OPS:
                pass
            else:
                ignored[command] = ignored.get(command, 0) + 1
    return Toolpath(source, np.array(times), np.array(positions), np.array(filament), np.array(lines, dtype=np.int64),
                    tuple(sorted(ignored.items())))


def ignored_summary(toolpath: Toolpath) -> str | None:
    """One line naming the ignored commands and their counts, or None."""
    if not toolpath.ignored:
        return None
    total = sum(c for _, c in toolpath.ignored)
    listing = ", ".join(f"{name} ({count})" for name, count in toolpath.ignored)
    return f"{toolpath.source}: ignored {total} command(s) outside the supported G-code subset: {listing}"
