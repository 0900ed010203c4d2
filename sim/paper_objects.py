"""The paper's 15 Table I objects (Maldonado, Klank and Beetz 2010, Table I) as simulated solids.

Table I prints each object's name, a "Size (WxHxD in cm)" and its successes/trials on the real
robot. The size column is not used consistently (the Nivea gel's 17 is its height, the Leibniz
pack's 22 its length), so each object's resting pose, shape, mass and friction are choices, made
once in :data:`PAPER_OBJECTS` with the reasoning beside them (docs/objects.md shows the same
table). Every shape is a compound of MuJoCo primitives that MJX collides with the table and the
hand (:mod:`sim.parts`); the camera sees every part.

Shapes the paper's hard cases come from:

* Tape roll: a ring (six boxes round a hexagon), the hole through it;
* the porcelain cups: a body and a handle (three capsules);
* Green Teapot: a body, a lid and its knob, a spout (a slanted capsule) and a handle;
* Nivea Shower gel: a flat bottle 3 cm deep, rounded sides (a box between two cylinders), a
  cap, and low friction (wet, smooth plastic);
* Melitta Coffee Filters Small: a pack 2 cm thin, standing on its edge.

Solid where the real object is hollow (the cups, the teapot, the paper towel's core): the camera
then sees a closed top where a real cup is open; a pinch closes on the outside either way.
"""

from __future__ import annotations

import dataclasses
import functools
import math

from .objects import ObjectSpec
from .parts import Part

__all__ = ["PaperObject", "PAPER_OBJECTS", "paper_objects"]

CM = 0.01


@dataclasses.dataclass(frozen=True)
class PaperObject:
    """One Table I row and the choices that make it a simulated object."""

    name: str
    """As Table I prints it."""
    printed_size: str
    """Table I's "Size (WxHxD in cm)", as printed."""
    successes: int
    trials: int
    pose: str
    """How it rests on the table (the reading of the printed size)."""
    parts: tuple[Part, ...]
    """The convex parts, centimetres turned into metres (z up, base on z = 0)."""
    mass: float
    friction: float
    why: str
    """The reasoning behind the choices."""

    def spec(self) -> ObjectSpec:
        return ObjectSpec.compound(self.parts, self.mass, self.friction, name=self.name)


def _ring(outer: float, inner: float, height: float, n: int = 6) -> tuple[Part, ...]:
    """A ring of ``n`` boxes round an n-gon (outer and inner across-flats diameters, cm)."""
    t = (outer - inner) / 2
    r_mid = (outer + inner) / 4
    length = outer * math.tan(math.pi / n)  # the outer flat's length
    return tuple(
        Part.box(
            length * CM,
            t * CM,
            height * CM,
            at=(
                r_mid * CM * math.cos(a + math.pi / 2),
                r_mid * CM * math.sin(a + math.pi / 2),
                height / 2 * CM,
            ),
            yaw=a,
        )
        for a in (2 * math.pi * k / n for k in range(n))
    )


def _tapered(top: float, base: float, height: float, steps: int = 3) -> tuple[Part, ...]:
    """A body narrowing from ``top`` to ``base`` diameter (cm): ``steps`` stacked cylinders."""
    h = height / steps
    return tuple(
        Part.cylinder(
            (base + (top - base) * (k + 0.5) / steps) * CM, h * CM, at=(0, 0, (k + 0.5) * h * CM)
        )
        for k in range(steps)
    )


def _handle(x0: float, reach: float, z_low: float, z_high: float, thick: float):
    """A C-shaped handle on the +x side: out from the wall at ``x0``, ``reach`` cm far, between
    the heights ``z_low`` and ``z_high`` (cm), of ``thick`` cm round section: three capsules."""
    x1 = x0 + reach
    pts = [(x0, 0, z_high), (x1, 0, z_high), (x1, 0, z_low), (x0, 0, z_low)]
    pts = [tuple(v * CM for v in p) for p in pts]
    return tuple(Part.capsule(thick * CM, a, b) for a, b in zip(pts, pts[1:], strict=False))


def _box(w: float, d: float, h: float) -> tuple[Part, ...]:
    return (Part.box(w * CM, d * CM, h * CM, at=(0, 0, h / 2 * CM)),)


def _cup(handle: bool) -> tuple[Part, ...]:
    """6 cm across and 4 cm tall: a porcelain espresso cup's straight wall and a handle; a
    paper cup's slight taper (5.2 cm across at its base)."""
    if handle:
        body = (Part.cylinder(6 * CM, 4 * CM, at=(0, 0, 2 * CM)),)
        return body + _handle(2.8, 1.8, 0.8, 3.4, 0.8)
    return _tapered(6.0, 5.2, 4.0, steps=2)


def _teapot() -> tuple[Part, ...]:
    body = Part.cylinder(12 * CM, 11 * CM, at=(0, 0, 5.5 * CM))
    lid = Part.cylinder(8 * CM, 2.5 * CM, at=(0, 0, 12.25 * CM))
    knob = Part.sphere(3.4 * CM, at=(0, 0, 15.2 * CM))
    spout = Part.capsule(2.2 * CM, (-5.0 * CM, 0, 3.5 * CM), (-10.4 * CM, 0, 10.0 * CM))
    return (body, lid, knob, spout, *_handle(5.6, 4.5, 2.5, 9.5, 1.2))


def _nivea() -> tuple[Part, ...]:
    core = Part.box(5 * CM, 3 * CM, 14.5 * CM, at=(0, 0, 7.25 * CM))
    sides = tuple(Part.cylinder(3 * CM, 14.5 * CM, at=(x * CM, 0, 7.25 * CM)) for x in (-2.5, 2.5))
    cap = Part.cylinder(2.6 * CM, 2.5 * CM, at=(0, 0, 15.75 * CM))
    return (core, *sides, cap)


PAPER_OBJECTS: tuple[PaperObject, ...] = (
    PaperObject(
        "Tape roll",
        "5x5x4",
        2,
        4,
        "lying flat",
        _ring(5.0, 2.5, 4.0),
        0.06,
        0.9,
        "outer 5 cm across, 4 cm tall (the tape's width), a 2.5 cm core hole; lying flat is "
        "how a roll rests (on its edge it rolls); 60 g of tape, rubbery edges",
    ),
    PaperObject(
        "White Porcelain cup",
        "6x6x4",
        4,
        4,
        "upright",
        _cup(True),
        0.12,
        0.6,
        "6 cm across and 4 cm tall: the three cups' 6x6x4 read as footprint then height, as "
        "the tape roll's 5x5x4 and the Leibniz pack's 22x7x4 (read as W x H x D a 6 cm cup "
        "would taper to a 4 cm base: 52/100 lifted on an H100, tipped by the pinch); an "
        "espresso cup, its handle reaching 1.8 cm out; 120 g of glazed porcelain",
    ),
    PaperObject(
        "Blue Porcelain cup",
        "6x6x4",
        3,
        4,
        "upright",
        _cup(True),
        0.12,
        0.6,
        "the same printed size as the white cup: the same shape (the simulated camera sees no "
        "colour, so the blue glaze's weaker return is not modelled)",
    ),
    PaperObject(
        "Melitta Coffee Filters Small",
        "2x5x7",
        2,
        2,
        "standing on its long edge",
        _box(7.0, 2.0, 5.0),
        0.05,
        0.7,
        "the printed size read as it is: 2 cm thin (W), 5 cm tall (H), 7 cm long (D), a pack "
        "standing on its edge as in a kitchen drawer; lying flat (2 cm tall) no fingertip gets "
        "under it (3/100 lifted on an H100); 50 g of paper",
    ),
    PaperObject(
        "Paper Towel",
        "28x7x7",
        4,
        4,
        "upright",
        (Part.cylinder(7 * CM, 28 * CM, at=(0, 0, 14 * CM)),),
        0.15,
        0.9,
        "a roll 7 cm across standing 28 cm tall (a roll lying down rolls away); solid (the core "
        "hole is not modelled), 150 g of paper",
    ),
    PaperObject(
        "Melitta Coffee Filters Big",
        "4x8x20",
        4,
        4,
        "lying flat",
        _box(20.0, 8.0, 4.0),
        0.12,
        0.7,
        "a pack of large filters lying on its face, 20 x 8 cm and 4 cm thick (on its edge it "
        "tips); 120 g",
    ),
    PaperObject(
        "Assam-Blend Tea box",
        "7x10x17",
        4,
        4,
        "upright",
        _box(10.0, 7.0, 17.0),
        0.12,
        0.9,
        "a cardboard tea box standing 17 cm tall on its 10 x 7 cm end, as tea boxes stand; "
        "120 g of tea bags",
    ),
    PaperObject(
        "Can of Peas",
        "11x7x7",
        4,
        4,
        "upright",
        (Part.cylinder(7 * CM, 11 * CM, at=(0, 0, 5.5 * CM)),),
        0.45,
        0.6,
        "a tin 7 cm across and 11 cm tall (the 11 is its height); 400 g of peas and water",
    ),
    PaperObject(
        "Soup Box (Heisse Tasse)",
        "11x7x7",
        4,
        4,
        "upright",
        _box(7.0, 7.0, 11.0),
        0.08,
        0.9,
        "a cardboard box of soup sachets standing 11 cm tall on its 7 x 7 cm end; 80 g",
    ),
    PaperObject(
        "Green Teapot",
        "22x17x12",
        1,
        1,
        "upright",
        _teapot(),
        0.70,
        0.6,
        "22 cm from spout tip to handle (W), 17 cm tall to the knob (H), a body 12 cm across "
        "(D); ceramic, empty, 700 g",
    ),
    PaperObject(
        "Peppermint Tea box",
        "16x7x6",
        4,
        4,
        "upright",
        _box(7.0, 6.0, 16.0),
        0.10,
        0.9,
        "a cardboard tea box standing 16 cm tall on its 7 x 6 cm end (the 16 is its height, as "
        "the Nivea gel's 17); 100 g",
    ),
    PaperObject(
        "Nivea Shower gel",
        "17x8x3",
        1,
        8,
        "upright",
        _nivea(),
        0.28,
        0.35,
        "a flat bottle 17 cm tall (with its cap), 8 cm wide and 3 cm deep, with rounded sides; "
        "250 ml of gel; wet, smooth plastic: the slipperiest object (friction 0.35)",
    ),
    PaperObject(
        "Iced Tea",
        "27x10x10",
        4,
        4,
        "lying on its side",
        _box(27.0, 10.0, 10.0),
        0.50,
        0.8,
        "a carton (Sec. IV calls it the Ice Tea box) read as printed: 27 cm long (W), 10 cm "
        "tall (H) and deep (D), lying on its side; standing 27 cm tall on its 10 x 10 cm base "
        "it tipped at the touch of a fingertip in half the trials (51/100 knocked over on an "
        "H100), the 13 cm hand opening leaving 1.5 cm each side; half a litre left in it",
    ),
    PaperObject(
        "Leibniz cookies",
        "22x7x4",
        4,
        4,
        "lying flat",
        _box(22.0, 7.0, 4.0),
        0.20,
        0.8,
        "a 200 g pack of biscuits lying flat, 22 cm long, 7 cm wide, 4 cm tall",
    ),
    PaperObject(
        "Paper cup",
        "6x6x4",
        3,
        4,
        "upright",
        _cup(False),
        0.01,
        0.7,
        "6 cm across and 4 cm tall (as the porcelain cups), tapering to 5.2 cm at its base, no "
        "handle; an empty paper cup weighs 10 g",
    ),
)
"""Table I's rows in its order, with the choices that make each a simulated object."""


@functools.cache
def paper_objects() -> tuple[ObjectSpec, ...]:
    """The 15 objects as :class:`sim.ObjectSpec` s, in Table I's order."""
    return tuple(p.spec() for p in PAPER_OBJECTS)


def _parts_words(parts: tuple[Part, ...]) -> str:
    counts = {k: sum(p.kind == k for p in parts) for k in ("box", "cylinder", "capsule", "sphere")}
    return ", ".join(
        f"{n} {k}{'es' if k == 'box' and n > 1 else 's' if n > 1 else ''}"
        for k, n in counts.items()
        if n
    )


def choices_markdown() -> str:
    """:data:`PAPER_OBJECTS` as a markdown table (docs/objects.md holds it)."""
    lines = [
        "| object (Table I) | printed WxHxD (cm) | paper | pose | parts | mass (kg) | friction | why |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in PAPER_OBJECTS:
        lines.append(
            f"| {p.name} | {p.printed_size} | {p.successes}/{p.trials} | {p.pose} | "
            f"{_parts_words(p.parts)} | {p.mass:g} | {p.friction:g} | {p.why} |"
        )
    return "\n".join(lines)
