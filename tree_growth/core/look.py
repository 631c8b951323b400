"""How a tree looks: bark tube detail, thickness, flare and leaves (bpy-free).

One frozen dataclass declares every look setting with its range and tooltip; the tree
object's geometry-nodes modifier has one input per field (blender/geometry_nodes.py
builds them from this declaration), and the settings schema composes it as its "look"
section. The leaf object / collection an artist picks are pointers on the modifier, not
settings here.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from .errors import TreeGrowthError
from .generators.params import make, param

#: level of detail: share of the full-detail triangle count (an artist picks one per tree)
DETAIL_LEVELS = {"high": 1.0, "medium": 0.35, "low": 0.1}
LEAF_ORIENTATIONS = ("along", "up", "outward", "random")


@dataclass(frozen=True)
class Look:
    sides: int = param(10, 3, 32, "Vertices around every limb at full detail (lower detail uses fewer)",
                       label="Sides")
    rings: int = param(2, 1, 16, "Rings between two kept nodes along a limb: higher makes bends rounder",
                       label="Smoothness")
    detail: str = param("high", choices=tuple(DETAIL_LEVELS),
                        doc="Level of detail: high 100 %, medium 35 %, low 10 % of the triangles",
                        label="Level of Detail")
    thickness: float = param(1.0, 0.01, 100.0, "Multiplies every branch radius", soft=(0.1, 5.0),
                             label="Thickness")
    flare: float = param(0.6, 0.0, 3.0, "How much wider the trunk gets at the ground (0: none)",
                         label="Trunk Flare")
    leaves: bool = param(True, doc="Grow leaves on the twigs", label="Leaves")
    leaf_density: float = param(40.0, 0.0, 1000.0, "Leaves per metre of twig", soft=(0.0, 200.0),
                                label="Leaf Density")
    leaf_size: float = param(0.12, 0.001, 10.0, "Leaf length", unit="LENGTH", soft=(0.01, 0.5),
                             label="Leaf Size")
    leaf_size_variation: float = param(0.3, 0.0, 1.0, "Random share of the leaf size (0: all alike)",
                                       label="Size Variation")
    leaf_orientation: str = param("along", choices=LEAF_ORIENTATIONS,
                                  doc="Along the twig, facing up, pointing outward, or at random",
                                  label="Leaf Orientation")
    leaf_reach: float = param(4.0, 1.0, 100.0,
                              "Leaves grow on limbs up to this many times as thick as a twig (by da Vinci's rule: up to "
                              "Reach squared tips)",
                              soft=(1.0, 10.0), label="Leaf Reach")
    leaf_seed: int = param(0, 0, 100000, "Random leaf placement and size", label="Leaf Seed")


def make_look(**values) -> Look:
    """A validated Look; unknown names and out-of-range values raise TreeGrowthError."""
    try:
        return make(Look, **values)
    except TreeGrowthError:
        raise
    except (ValueError, TypeError) as exc:  # params.make speaks plain ValueError
        raise TreeGrowthError(f"look: {exc}") from exc


def look_fields() -> tuple[str, ...]:
    return tuple(f.name for f in fields(Look))
