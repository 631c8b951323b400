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
    leaf_density: float = param(0.0, 0.0, 1000.0, "Leaves per metre of twig (0: automatic, as many "
                                "to a twig on any crown size: 40 a metre on a 3 m crown)", soft=(0.0, 200.0),
                                label="Leaf Density")
    leaf_size: float = param(0.0, 0.0, 10.0, "Leaf length (0: automatic, 4 % of the crown's largest side: "
                             "12 cm on a 3 m crown)", unit="LENGTH", soft=(0.0, 0.5), label="Leaf Size")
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


#: the automatic leaves, as a share of the crown's largest side: a tree looks the same at any scale
#: (the branches and radii already do); on a 3 m crown, 12 cm leaves 40 to a metre of twig
AUTO_LEAF_SIZE = 0.04
AUTO_LEAVES_PER_CROWN = 120.0


def with_auto_leaves(values: dict, crown_extent) -> dict:
    """Look values with an automatic (0) leaf size or density worked out for a crown whose
    largest side is ``crown_extent`` metres (None: unknown, 3 m assumed); a value left out is the
    default, automatic."""
    extent = float(crown_extent) if crown_extent and crown_extent > 0 else 3.0
    out = dict(values)
    if out.get("leaf_size", 0.0) == 0:
        out["leaf_size"] = min(max(AUTO_LEAF_SIZE * extent, 0.001), 10.0)  # within the setting's range
    if out.get("leaf_density", 0.0) == 0:
        out["leaf_density"] = min(AUTO_LEAVES_PER_CROWN / extent, 1000.0)
    return out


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
