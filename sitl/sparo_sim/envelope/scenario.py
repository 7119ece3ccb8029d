"""What a sweep flies: blocks of perches over a grid, with seeded random speed, offset and heading.

A block is the product ``sections x masses x diameters x angles (x speeds) x reps``; where a block has
no speed list, each perch draws its speed from ``speed_range_m_s``. Every perch draws its lateral
offset from ``[-offset_max_m, +offset_max_m]`` (the tracking error of a real approach; +-2 cm by
default) - the reps of a cell as a Latin hypercube over speed and offset - and its heading from
[0, 90) deg (quad-X symmetry). Perch ``i`` of a sweep with seed ``S``
has the seed ``derive_seed(S, i)`` and everything random about it comes from that seed, so a perch
is the same wherever it runs (process pool or cluster) and a sweep is reproducible from (spec, S).

The default sweep (>= 2,000 perches for the two masses of the paper, Figs. 8-9):

- ``map``    round targets 0.5-18 cm x approach angle 0-90 deg, speeds 0.2-0.6 m/s, offsets +-2 cm
- ``square`` square targets (outer diameter, Fig. 8b) 2-18 cm x 0-90 deg, same speeds and offsets
- ``speed``  2, 5 and 10 cm targets at 0, 45, 90 deg over contact speeds 0.05-2 m/s
"""

from __future__ import annotations

import itertools
import random
from dataclasses import asdict, dataclass

from sparo_sim.envelope.perch import Scenario

PAPER_MASSES_KG = (2.3, 3.3)  # the paper's vehicle, and with its 1 kg payload (Fig. 9)

MAP_DIAMETERS_M = (0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.065, 0.07, 0.08, 0.10, 0.12, 0.14, 0.15,
                   0.16, 0.18)
SQUARE_DIAMETERS_M = (0.02, 0.04, 0.065, 0.08, 0.10, 0.12, 0.15, 0.18)
ANGLES_DEG = tuple(float(a) for a in range(0, 91, 10))
SQUARE_ANGLES_DEG = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
SPEED_DIAMETERS_M = (0.02, 0.05, 0.10)
SPEED_ANGLES_DEG = (0.0, 45.0, 90.0)
SPEEDS_M_S = (0.05, 0.08, 0.10, 0.12, 0.15, 0.20, 0.30, 0.50, 0.80, 1.20, 1.60, 2.00)
NOMINAL_SPEED_RANGE_M_S = (0.2, 0.6)   # around the planner's 0.3 m/s contact speed
NOMINAL_OFFSET_MAX_M = 0.02            # tip tracking error of a real approach


@dataclass(frozen=True)
class Block:
    name: str
    sections: tuple[str, ...]
    diameters_m: tuple[float, ...]
    angles_deg: tuple[float, ...]
    reps: int
    masses_kg: tuple[float, ...] = PAPER_MASSES_KG
    speeds_m_s: tuple[float, ...] | None = None            # a grid axis, or
    speed_range_m_s: tuple[float, float] = NOMINAL_SPEED_RANGE_M_S  # drawn per perch
    offset_max_m: float = NOMINAL_OFFSET_MAX_M

    def count(self) -> int:
        n = len(self.sections) * len(self.masses_kg) * len(self.diameters_m) * len(self.angles_deg) * self.reps
        return n * (len(self.speeds_m_s) if self.speeds_m_s else 1)


@dataclass(frozen=True)
class SweepSpec:
    blocks: tuple[Block, ...]
    seed: int = 0

    def count(self) -> int:
        return sum(b.count() for b in self.blocks)

    def to_dict(self) -> dict:
        return {"seed": self.seed, "blocks": [asdict(b) for b in self.blocks]}

    @classmethod
    def from_dict(cls, d: dict) -> "SweepSpec":
        blocks = []
        for b in d["blocks"]:
            kw = dict(b)
            for k in ("sections", "diameters_m", "angles_deg", "masses_kg", "speed_range_m_s"):
                kw[k] = tuple(kw[k])
            kw["speeds_m_s"] = tuple(kw["speeds_m_s"]) if kw.get("speeds_m_s") else None
            blocks.append(Block(**kw))
        return cls(blocks=tuple(blocks), seed=int(d.get("seed", 0)))


def default_spec(masses_kg=PAPER_MASSES_KG, seed: int = 0, reps: int | None = None) -> SweepSpec:
    """The default sweep; ``reps`` scales the map and square blocks (default 4 and 3)."""
    masses = tuple(float(m) for m in masses_kg)
    r_map = 4 if reps is None else reps
    r_sq = 3 if reps is None else max(1, reps - 1)
    r_sp = 2 if reps is None else max(1, reps // 2)
    return SweepSpec(seed=seed, blocks=(
        Block("map", ("round",), MAP_DIAMETERS_M, ANGLES_DEG, r_map, masses),
        Block("square", ("square",), SQUARE_DIAMETERS_M, SQUARE_ANGLES_DEG, r_sq, masses),
        Block("speed", ("round",), SPEED_DIAMETERS_M, SPEED_ANGLES_DEG, r_sp, masses, speeds_m_s=SPEEDS_M_S,
              offset_max_m=0.01),
    ))


def derive_seed(sweep_seed: int, index: int) -> int:
    """The seed of perch ``index`` (string seeding is SHA-512 based: the same in every process)."""
    return random.Random(f"sparo-envelope:{int(sweep_seed)}:{int(index)}").randrange(2 ** 31)


def scenarios(spec: SweepSpec) -> list[Scenario]:
    """Every perch of the sweep, in a fixed order (index = position).

    Within a grid cell the ``reps`` perches are a Latin hypercube over (speed, offset): each perch
    takes its own stratum of the speed range and of the offset range (strata paired by a seeded
    shuffle), jittered within it - so a cell's few perches cover both ranges instead of clustering."""
    out: list[Scenario] = []
    cell = 0
    for b in spec.blocks:
        speeds = b.speeds_m_s or (None,)
        for section, mass, dia, ang, speed in itertools.product(
                b.sections, b.masses_kg, b.diameters_m, b.angles_deg, speeds):
            cell_rng = random.Random(f"sparo-envelope-cell:{int(spec.seed)}:{cell}")
            cell += 1
            speed_strata = list(range(b.reps))
            offset_strata = list(range(b.reps))
            cell_rng.shuffle(speed_strata)
            cell_rng.shuffle(offset_strata)
            for rep in range(b.reps):
                i = len(out)
                seed = derive_seed(spec.seed, i)
                rng = random.Random(seed)
                lo, hi = b.speed_range_m_s
                v = speed if speed is not None else lo + (hi - lo) * (speed_strata[rep] + rng.random()) / b.reps
                off = b.offset_max_m * (-1.0 + 2.0 * (offset_strata[rep] + rng.random()) / b.reps)
                yaw = rng.uniform(0.0, 90.0)
                out.append(Scenario(index=i, seed=seed, diameter_m=float(dia), section=section,
                                    angle_deg=float(ang), mass_kg=float(mass), speed_m_s=round(v, 4),
                                    offset_m=round(off, 5), yaw_deg=round(yaw, 2), block=b.name))
    return out
