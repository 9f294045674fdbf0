"""How household30.toml, rlgd70.toml and blobs.toml in graspsim/assets/object_sets/ were made (run once; the TOML
files are the data, and an id keeps its shape forever: to change a set, add ids and bump its version).

    python experiments/make_object_sets.py
"""

from __future__ import annotations

import numpy as np

import graspsim  # noqa: F401
from graspsim.paths import OBJECT_SETS_DIR
from graspsim.scene.objects import FAMILIES

# the bilateral cross-modal fusion paper's desk: 30 distinct household objects.  Each gets its real mass range
# (kg, drawn per attempt) from typical product figures, written into the TOML beside it; containers that are
# hollow or filled get a shell with contents (wall, content density, fill height), which moves their centre of
# mass and inertia the way a real one's are (graspsim.scene.objects.spec.Contents).
WATER = {"fill_density": 1000.0}
SODA = {"fill_density": 1040.0}  # sugared soft drink, about 1.04 g/ml
HOUSEHOLD30: dict[str, tuple[str, dict[str, float], tuple[float, float], str, dict[str, float] | None]] = {
    "mug_white": ("mug", {"radius": 0.036, "height": 0.095, "wall": 0.005}, (0.30, 0.36),
                  "a 300 ml ceramic mug: 300-360 g (catalogue figures); empty, its wall is the modelled shell", None),
    "mug_blue": ("mug", {"radius": 0.032, "height": 0.085, "wall": 0.004}, (0.22, 0.28),
                 "a 250 ml ceramic mug: 220-280 g; empty", None),
    "water_bottle": ("bottle", {"radius": 0.032, "height": 0.2, "neck_radius": 0.014}, (0.475, 0.49),
                     "a full 500 ml PET water bottle: about 515 g; this shape holds 477 ml, filled to 90 % of its "
                     "height: 465 g of water + a 10-25 g bottle", {"wall_m": 0.001, **WATER, "fill_fraction": 0.9}),
    "soda_bottle": ("bottle", {"radius": 0.028, "height": 0.16, "neck_radius": 0.012}, (0.305, 0.315),
                    "a full 300 ml PET soft-drink bottle: about 320 g; this one holds 281 ml to 90 % of its height: "
                    "292 g of drink + a 13-23 g bottle", {"wall_m": 0.001, **SODA, "fill_fraction": 0.9}),
    "dip_bowl": ("bowl", {"radius": 0.036, "depth": 0.035, "wall": 0.004}, (0.06, 0.09),
                 "a 7 cm ceramic dip bowl: 60-90 g; empty", None),
    "banana": ("banana", {"length": 0.18, "radius": 0.018, "bend": 0.9}, (0.12, 0.15),
               "USDA FoodData Central: a medium banana (18-20 cm) is 118 g peeled, 120-150 g whole", None),
    "apple_red": ("apple", {"radius": 0.036, "height_ratio": 0.92}, (0.15, 0.19),
                  "USDA FoodData Central: a medium apple (7.6 cm across) 182 g; 150-190 g at 7.3 cm", None),
    "orange": ("orange", {"radius": 0.036}, (0.13, 0.16), "USDA FoodData Central: a medium orange 131-140 g", None),
    "mango": ("mango", {"length": 0.1, "width": 0.068}, (0.17, 0.22),
              "a small mango, 10 cm long: 170-220 g (produce size grades)", None),
    "ballpoint_pen": ("pen", {"radius": 0.0055, "length": 0.14}, (0.005, 0.007),
                      "a BIC Cristal ballpoint: about 6 g", None),
    "marker": ("pen", {"radius": 0.009, "length": 0.13}, (0.012, 0.018),
               "a whiteboard or permanent marker: 12-18 g", None),
    "table_knife": ("knife", {"blade_length": 0.11, "handle_length": 0.1, "width": 0.02}, (0.05, 0.08),
                    "a 21 cm stainless dinner knife: 50-80 g", None),
    "hair_comb": ("comb", {"length": 0.15, "width": 0.035, "thickness": 0.004}, (0.008, 0.014),
                  "a 15 cm plastic comb: about 10 g", None),
    "masking_tape": ("tape_roll", {"outer_radius": 0.036, "inner_radius": 0.024, "width": 0.018}, (0.05, 0.07),
                     "a full roll of 18 mm x 50 m masking tape: 50-70 g", None),
    "tape_measure": ("tape_measure", {"size": 0.068, "thickness": 0.034}, (0.20, 0.28),
                     "a 5 m pocket tape measure: 200-280 g", None),
    "screwdriver_flat": ("screwdriver", {"handle_radius": 0.015, "handle_length": 0.095, "shaft_length": 0.1},
                         (0.05, 0.07), "a 6 x 100 mm flat screwdriver: 50-70 g", None),
    "screwdriver_small": ("screwdriver", {"handle_radius": 0.011, "handle_length": 0.08, "shaft_length": 0.075},
                          (0.025, 0.035), "a 3 x 75 mm screwdriver: 25-35 g", None),
    "peeler": ("peeler", {"handle_length": 0.1, "blade_width": 0.04}, (0.03, 0.05),
               "a swivel vegetable peeler: 30-50 g", None),
    "rubiks_cube": ("rubiks_cube", {"size": 0.057}, (0.075, 0.10),
                    "a 57 mm 3 x 3 cube: about 100 g (the original), 75 g (speed cubes)", None),
    "doll": ("doll", {"height": 0.2, "girth": 0.038}, (0.08, 0.13), "a 20 cm plastic doll: 80-130 g", None),
    "umbrella_folded": ("umbrella", {"length": 0.26, "radius": 0.026}, (0.22, 0.32),
                        "a compact folding umbrella: 220-320 g", None),
    "tissue_box": ("box", {"x": 0.11, "y": 0.07, "z": 0.055}, (0.07, 0.10),
                   "a small box of 50-60 facial tissues: 70-100 g", None),
    "phone": ("box", {"x": 0.15, "y": 0.072, "z": 0.008}, (0.17, 0.20),
              "a 6.1 inch smartphone, 147 x 72 x 8 mm: 170-200 g (174 g for an iPhone 13)", None),
    "soda_can": ("cylinder", {"radius": 0.033, "height": 0.122}, (0.36, 0.375),
                 "a full 355 ml aluminium can: about 368 g (355 ml of drink + a 13-15 g can)",
                 {"wall_m": 0.0005, **SODA, "fill_fraction": 0.85}),
    "glue_stick": ("cylinder", {"radius": 0.012, "height": 0.095}, (0.03, 0.045),
                   "a 20-25 g glue stick in its tube: 30-45 g", None),
    "tennis_ball": ("sphere", {"radius": 0.033}, (0.056, 0.0594),
                    "ITF Rules of Tennis, Appendix I: 56.0-59.4 g; a hollow rubber core under felt",
                    {"wall_m": 0.006}),
    "soap_bar": ("ellipsoid", {"rx": 0.045, "ry": 0.03, "flatness": 0.6}, (0.09, 0.125),
                 "a bar of soap: 90-125 g (100 g and 113 g retail bars)", None),
    "sponge": ("box", {"x": 0.09, "y": 0.06, "z": 0.03}, (0.01, 0.02),
               "a 9 x 6 x 3 cm kitchen sponge, dry: 10-20 g", None),
    "eraser": ("box", {"x": 0.05, "y": 0.022, "z": 0.012}, (0.018, 0.024),
               "a 50 x 22 x 12 mm vinyl eraser (PVC, about 1.5 g/cm^3): about 20 g", None),
    "toy_blob": ("blob", {"size": 0.06, "complexity": 0.5, "shape_seed": 7}, (0.04, 0.08),
                 "a 6 cm plastic toy, or an EGAD shape 3D-printed at partial infill: 40-80 g", None),
}

# RLGD (the LAH-Net paper): over 70 desktop objects: daily necessities, fruit replicas, tools, everyday items
RLGD_COUNTS = {
    "mug": 5,
    "bottle": 5,
    "bowl": 3,
    "comb": 4,
    "tape_roll": 3,
    "pen": 5,
    "knife": 3,
    "apple": 5,
    "orange": 4,
    "mango": 4,
    "banana": 4,
    "screwdriver": 5,
    "tape_measure": 4,
    "peeler": 4,
    "doll": 4,
    "umbrella": 3,
    "rubiks_cube": 3,
    "box": 4,
    "cylinder": 3,
}


RLGD_BOTTLE = {"wall_m": 0.001, **WATER, "fill_fraction": 0.15}
RLGD_BOTTLE_NOTE = "version 2: a PET shell with water to 15 % of its height (was a uniform solid)"


def _fmt(params: dict[str, float]) -> str:
    return ", ".join(f"{k} = {float(round(v, 4))!r}" for k, v in params.items())


def write(name: str, description: str, entries: list[tuple], version: int = 1) -> None:
    """Entries are (id, family, params) or (id, family, params, mass_kg | None, reference, contents | None)."""
    lines = [
        f"# {description}",
        "# Generated once by experiments/make_object_sets.py; ids keep their shapes forever.",
        "",
        f'name = "{name}"',
        f'description = "{description}"',
        f"version = {version}",
        "",
    ]
    for object_id, family, params, *physical in entries:
        lines += ["[[objects]]", f'id = "{object_id}"', f'family = "{family}"', f"params = {{ {_fmt(params)} }}"]
        mass, reference, contents = physical or (None, None, None)
        if mass is not None:
            lines.append(f"mass_kg = [{mass[0]!r}, {mass[1]!r}]  # {reference}")
        if contents:
            comment = f"  # {reference}" if mass is None and reference else ""
            lines.append(f"contents = {{ {_fmt(contents)} }}{comment}")
        lines.append("")
    (OBJECT_SETS_DIR / f"{name}.toml").write_text("\n".join(lines))


def main() -> None:
    write(
        "household30",
        "30 household objects on a desk (the bilateral cross-modal fusion paper)",
        [(i, *entry) for i, entry in HOUSEHOLD30.items()],
        version=2,  # 2: real masses and contents; the shapes are those of version 1
    )
    rng = np.random.default_rng(2004)
    rlgd = []
    for family, count in RLGD_COUNTS.items():
        for n in range(count):
            params = FAMILIES[family].draw(rng)
            if family == "box":  # desktop boxes: graspable across one side
                params["y"] = float(rng.uniform(0.03, 0.075))
            if family == "cylinder":
                params["radius"] = float(rng.uniform(0.015, 0.04))
            if family == "bottle":  # the family's light density is a bottle nearly empty: a shell, a little water
                rlgd.append((f"{family}_{n + 1:02d}", family, params, None, RLGD_BOTTLE_NOTE, RLGD_BOTTLE))
            else:
                rlgd.append((f"{family}_{n + 1:02d}", family, params))
    write("rlgd70", f"{len(rlgd)} desktop objects across RLGD's categories (the LAH-Net paper)", rlgd, version=2)
    blobs = [
        (f"blob_c{int(round(10 * c)):02d}", "blob", {"size": 0.06, "complexity": c, "shape_seed": 100 + i})
        for i, c in enumerate(np.linspace(0.0, 1.0, 11))
    ]
    write("blobs", "EGAD-like random shapes of graded complexity, 0.0 to 1.0", blobs)


if __name__ == "__main__":
    main()
