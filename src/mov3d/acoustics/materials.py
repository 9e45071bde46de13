"""Materials for modal sound: elastic constants, density and Rayleigh damping.

Damping convention (the only one in mov3d): ``C = α M + β K``. A mode of angular frequency ω then
decays as ``exp(-d t)`` with ``d = (α + β ω²) / 2`` and rings at the damped frequency
``ω_d = ω sqrt(1 - ξ²)``, ``ξ = d / ω``. (KleinPAT, NeuralSound and ObjectFolder tabulate α and β
in this form; Sound20K's generator swaps the two letters.)

Ids: a material's id is its index in :data:`MATERIAL_NAMES`. Ids are stored in voxel files and
datasets, so the list only ever grows at the end.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from mov3d.errors import ParameterError, UnknownNameError


@dataclass(frozen=True)
class Material:
    """An isotropic linear-elastic material.

    Attributes:
        name: lower-case name.
        density_kg_m3: ρ.
        youngs_modulus_pa: E.
        poisson_ratio: ν, in (-1, 0.5).
        alpha: Rayleigh mass-proportional damping α, 1/s.
        beta: Rayleigh stiffness-proportional damping β, s.
        source: where the numbers come from.
    """

    name: str
    density_kg_m3: float
    youngs_modulus_pa: float
    poisson_ratio: float
    alpha: float
    beta: float
    source: str

    @property
    def id(self) -> int:
        return MATERIAL_NAMES.index(self.name)

    @property
    def wave_speed_m_s(self) -> float:
        """sqrt(E / ρ): the bar wave speed that all modal frequencies scale with."""
        return float(np.sqrt(self.youngs_modulus_pa / self.density_kg_m3))

    def decay_rate(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """Modal decay rate d = (α + β ω²) / 2, 1/s, for undamped angular frequencies ω (rad/s)."""
        omega = np.asarray(omega_rad_s, dtype=np.float64)
        return 0.5 * (self.alpha + self.beta * omega**2)

    def to_dict(self) -> dict:
        return asdict(self)


_KLEINPAT = ("KleinPAT (Wang & James 2019) material table, as used by NeuralSound (Jin et al. 2022) "
             "and ObjectFolder (Gao et al. 2021)")

MATERIALS: dict[str, Material] = {m.name: m for m in [
    Material("ceramic", 2700, 7.2e10, 0.19, 6.0, 1e-7, _KLEINPAT),
    Material("glass", 2600, 6.2e10, 0.20, 1.0, 1e-7, _KLEINPAT),
    Material("wood", 750, 1.1e10, 0.25, 60.0, 2e-6, _KLEINPAT),
    Material("plastic", 1070, 1.4e9, 0.35, 30.0, 1e-6, _KLEINPAT),
    Material("iron", 8000, 2.1e11, 0.28, 5.0, 1e-7, _KLEINPAT),
    Material("polycarbonate", 1190, 2.4e9, 0.37, 0.5, 4e-7, _KLEINPAT),
    Material("steel", 7850, 2.0e11, 0.29, 5.0, 3e-8, _KLEINPAT),
    # Elastic constants: handbook values for 6061-T6 aluminium (E 68.9 GPa, ρ 2700 kg/m³, ν 0.33;
    # ASM Handbook Vol. 2). No measured Rayleigh pair in KleinPAT: damping taken as iron's.
    Material("aluminium", 2700, 6.89e10, 0.33, 5.0, 1e-7,
             "ASM Handbook Vol. 2 (6061-T6); damping assumed equal to KleinPAT's iron"),
    # Stones: mid-range values of intact rock from rock-mechanics references (e.g. Goodman,
    # "Introduction to Rock Mechanics", 2nd ed., appendix tables; ranges are wide, ±30% and more).
    # Damping assumed between ceramic and wood (stone rings shorter than ceramic).
    Material("granite", 2650, 5.0e10, 0.25, 10.0, 2e-7,
             "rock-mechanics handbook mid-range values (Goodman 1989); damping assumed"),
    Material("marble", 2700, 5.5e10, 0.27, 10.0, 2e-7,
             "rock-mechanics handbook mid-range values (Goodman 1989); damping assumed"),
    Material("slate", 2800, 7.5e10, 0.25, 10.0, 2e-7,
             "rock-mechanics handbook mid-range values (Goodman 1989); damping assumed"),
    # White oak at 12% moisture: specific gravity 0.68 (ρ ≈ 750 kg/m³), modulus of elasticity along
    # the grain 12.3 GPa, ν_LR 0.37 (USDA Wood Handbook, FPL-GTR-190, Tables 5-2 and 5-3a).
    # Damping: KleinPAT's wood.
    Material("oak", 750, 1.23e10, 0.37, 60.0, 2e-6,
             "USDA Wood Handbook FPL-GTR-190 (white oak); damping from KleinPAT's wood"),
]}

MATERIAL_NAMES: list[str] = list(MATERIALS)
OBJECT_MATERIALS: list[str] = ["ceramic", "glass", "wood", "plastic", "iron", "polycarbonate", "steel"]
"""What sounding objects are made of in generated scenes (Sound20K-like; the floor may be another)."""


def get_material(name: str | Material) -> Material:
    """Look a material up by name (case-insensitive); a :class:`Material` passes through."""
    if isinstance(name, Material):
        return name
    key = str(name).strip().lower()
    if key == "aluminum":
        key = "aluminium"
    try:
        return MATERIALS[key]
    except KeyError:
        raise UnknownNameError(f"unknown material {name!r}; known: {', '.join(MATERIAL_NAMES)}") from None


def material_by_id(material_id: int) -> Material:
    if not 0 <= int(material_id) < len(MATERIAL_NAMES):
        raise ParameterError(f"material id must be in [0, {len(MATERIAL_NAMES)}), got {material_id}")
    return MATERIALS[MATERIAL_NAMES[int(material_id)]]
