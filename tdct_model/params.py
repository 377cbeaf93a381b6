"""The robot parameter object: one validated, immutable record loaded from YAML.

Every number the model uses lives here, in SI units, with its derived section properties.
Validation happens once, at construction, and names the bad field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .number_checks import finite_float

__all__ = ["DEFAULT_PARAMS_FILE", "SECTION_KEYS", "RobotParams", "load_params", "parse_override",
           "read_yaml_file"]

# Table 2 of the paper, shipped inside the package (package data), so a colcon install, a wheel
# and the venv all find it without the source tree; config/tdct_paper.yaml is the copy a user
# edits (tests/tdct_model/test_params.py keeps the two identical).
DEFAULT_PARAMS_FILE = Path(str(resources.files("tdct_model") / "data" / "tdct_paper.yaml"))


def _positive(name: str, value: Any) -> float:
    out = finite_float(value, name)
    if out <= 0.0:
        msg = f"{name} must be > 0, got {value!r}"
        raise ValueError(msg)
    return out


def _nonnegative(name: str, value: Any) -> float:
    out = finite_float(value, name)
    if out < 0.0:
        msg = f"{name} must be >= 0, got {value!r}"
        raise ValueError(msg)
    return out


def _vector(name: str, value: Any, size: int | None = None) -> tuple[float, ...]:
    if isinstance(value, str):
        value = [v for v in value.replace(" ", "").split(",") if v]
    try:
        items = list(value)
    except TypeError:
        msg = f"{name} must be a list of numbers, got {value!r}"
        raise ValueError(msg) from None
    if size is not None and len(items) != size:
        msg = f"{name} must have {size} entries, got {len(items)} ({value!r})"
        raise ValueError(msg)
    return tuple(finite_float(v, f"{name}[{i}]") for i, v in enumerate(items))


TRANSITION_MODELS = ("paper", "tendon_kink")
SECTION_KEYS = ("body_bending_stiffness", "body_torsional_stiffness", "body_axial_stiffness",
                "body_shear_stiffness")
_OPTIONAL = (*SECTION_KEYS, "tendon_offsets", "max_depth")
_NONE = ("", "none", "null", "~")


@dataclass(frozen=True)
class RobotParams:
    """Geometry, materials, tendons, densities, gravity and discretisation of a TDCT robot.

    Lengths in m, moduli in Pa, densities in kg/m, angles in rad, gravity in m/s^2 (world
    frame ``tdct_base``: z along the unloaded backbone, tendon 1 at +y).

    Another tendon-driven robot is described by its mechanics: the four ``body_*_stiffness``
    fields (EI, GJ in N m^2; EA, GA in N), given together, replace the section of the body
    derived from ``body_diameter``, ``channel_diameter`` and the body's moduli; its tendons
    may then sit anywhere (spacer disks: ``tendon_offset`` beyond the body, or one offset
    per tendon in ``tendon_offsets``). ``max_depth`` bounds the insertion depth (default
    ``length``; 0 for a robot without a sliding backbone, whose backbone fields then play
    no part).

    ``transition_model``: how the tendons cross the end of the Nitinol at d < L: ``paper``
    (Eq. (31), the default: reproduces the paper's figures) or ``tendon_kink`` (keeps the
    point force the tendon exerts where it changes direction there; continuous into d = L).
    """

    length: float = 0.160
    body_diameter: float = 0.020
    channel_diameter: float = 0.0015
    body_youngs_modulus: float = 0.85e6
    body_poisson_ratio: float = 0.5
    backbone_outer_diameter: float = 1.397e-3
    backbone_inner_diameter: float = 1.118e-3
    backbone_youngs_modulus: float = 83e9
    backbone_poisson_ratio: float = 0.33
    tendon_offset: float = 0.007
    tendon_angles: tuple[float, ...] = (
        math.pi / 2,
        math.pi,
        3 * math.pi / 2,
        0.0,
    )
    body_linear_density: float = 0.3436
    backbone_linear_density: float = 3.55e-3
    gravity: tuple[float, float, float] = (0.0, -9.81, 0.0)
    steps: int = 50
    max_tension: float = 10.0
    transition_model: str = "paper"
    body_bending_stiffness: float | None = None
    body_torsional_stiffness: float | None = None
    body_axial_stiffness: float | None = None
    body_shear_stiffness: float | None = None
    tendon_offsets: tuple[float, ...] | None = None
    max_depth: float | None = None
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("length", "body_diameter", "body_youngs_modulus",
                     "backbone_outer_diameter", "backbone_youngs_modulus", "max_tension"):
            set_(self, name, _positive(name, getattr(self, name)))
        for name in ("channel_diameter", "backbone_inner_diameter", "tendon_offset",
                     "body_linear_density", "backbone_linear_density"):
            set_(self, name, _nonnegative(name, getattr(self, name)))
        for name in ("body_poisson_ratio", "backbone_poisson_ratio"):
            nu = finite_float(getattr(self, name), name)
            if not -1.0 < nu <= 0.5:
                msg = f"{name} must be in (-1, 0.5], got {nu!r}"
                raise ValueError(msg)
            set_(self, name, nu)
        set_(self, "tendon_angles", _vector("tendon_angles", self.tendon_angles))
        if not self.tendon_angles:
            msg = "tendon_angles must list at least one tendon"
            raise ValueError(msg)
        set_(self, "gravity", _vector("gravity", self.gravity, 3))
        steps = self.steps
        if isinstance(steps, float) and steps.is_integer():
            steps = int(steps)
        if isinstance(steps, str) and steps.strip().isdigit():
            steps = int(steps)
        if isinstance(steps, bool) or not isinstance(steps, int) or not 4 <= steps <= 100_000:
            msg = f"steps must be an integer in [4, 100000], got {self.steps!r}"
            raise ValueError(msg)
        set_(self, "steps", steps)
        if self.transition_model not in TRANSITION_MODELS:
            msg = (f"transition_model must be one of {', '.join(TRANSITION_MODELS)}, got "
                   f"{self.transition_model!r}")
            raise ValueError(msg)
        if self.backbone_inner_diameter >= self.backbone_outer_diameter:
            msg = (f"backbone_inner_diameter ({self.backbone_inner_diameter!r}) must be smaller "
                   f"than backbone_outer_diameter ({self.backbone_outer_diameter!r})")
            raise ValueError(msg)
        if self.channel_diameter >= self.body_diameter:
            msg = (f"channel_diameter ({self.channel_diameter!r}) must be smaller than "
                   f"body_diameter ({self.body_diameter!r})")
            raise ValueError(msg)
        given = [n for n in SECTION_KEYS if getattr(self, n) is not None]
        if given and len(given) != len(SECTION_KEYS):
            missing = [n for n in SECTION_KEYS if n not in given]
            msg = (f"the body's section stiffnesses go together: {', '.join(given)} given "
                   f"without {', '.join(missing)}")
            raise ValueError(msg)
        for name in given:
            set_(self, name, _positive(name, getattr(self, name)))
        if self.tendon_offsets is not None:
            offs = _vector("tendon_offsets", self.tendon_offsets, self.n_tendons)
            for i, r in enumerate(offs):
                _nonnegative(f"tendon_offsets[{i}]", r)
            set_(self, "tendon_offsets", offs)
        if not given:
            # the section is the TDCT's silicone annulus: its tendon channels lie in it
            for i, r in enumerate(self.offsets):
                if r >= self.body_diameter / 2:
                    name = "tendon_offset" if self.tendon_offsets is None else f"tendon_offsets[{i}]"
                    msg = (f"{name} ({r!r}) must lie inside the body (< body_diameter/2 = "
                           f"{self.body_diameter / 2!r}); a robot with tendons outside its "
                           f"body gives its section as {', '.join(SECTION_KEYS)}")
                    raise ValueError(msg)
        if self.max_depth is not None:
            dmax = _nonnegative("max_depth", self.max_depth)
            if dmax > self.length:
                msg = f"max_depth ({dmax!r}) must be <= length ({self.length!r})"
                raise ValueError(msg)
            set_(self, "max_depth", dmax)

    # -- derived section properties (Eqs. 29-30) -------------------------------------------
    @property
    def n_tendons(self) -> int:
        return len(self.tendon_angles)

    @property
    def section_given(self) -> bool:
        """True when the body's section is given by its stiffnesses (another robot)."""
        return self.body_bending_stiffness is not None

    @property
    def depth_limit(self) -> float:
        """Deepest insertion d, m: ``max_depth``, or L when it is not set."""
        return self.length if self.max_depth is None else self.max_depth

    @property
    def offsets(self) -> tuple[float, ...]:
        """Distance of each tendon from the backbone, m (``tendon_offsets`` or the common
        ``tendon_offset``)."""
        if self.tendon_offsets is not None:
            return self.tendon_offsets
        return (self.tendon_offset,) * self.n_tendons

    # Body section stiffnesses (segment 1; the body's share in segment 2). Derived ones are
    # written as the products the model has always used, so the TDCT's results stay bitwise.
    @property
    def bending_stiffness(self) -> float:
        """E1 I1 of the body, N m^2."""
        if self.body_bending_stiffness is not None:
            return self.body_bending_stiffness
        return self.body_youngs_modulus * self.body_inertia

    @property
    def torsional_stiffness(self) -> float:
        """G1 J1 of the body (J1 = 2 I1 for the annulus), N m^2."""
        if self.body_torsional_stiffness is not None:
            return self.body_torsional_stiffness
        return self.body_shear_modulus * 2.0 * self.body_inertia

    @property
    def axial_stiffness(self) -> float:
        """E1 A1 of the body, N."""
        if self.body_axial_stiffness is not None:
            return self.body_axial_stiffness
        return self.body_youngs_modulus * self.body_area

    @property
    def shear_stiffness(self) -> float:
        """G1 A1 of the body, N."""
        if self.body_shear_stiffness is not None:
            return self.body_shear_stiffness
        return self.body_shear_modulus * self.body_area

    @property
    def backbone_bending_stiffness(self) -> float:
        """E2 I2 of the Nitinol tube, N m^2."""
        return self.backbone_youngs_modulus * self.backbone_inertia

    @property
    def body_area(self) -> float:
        """A1: silicone cross-section minus the central channel (tendon channels ignored)."""
        return math.pi / 4 * (self.body_diameter**2 - self.channel_diameter**2)

    @property
    def body_inertia(self) -> float:
        """I1 = I1x = I1y of the silicone annulus."""
        return math.pi / 64 * (self.body_diameter**4 - self.channel_diameter**4)

    @property
    def backbone_area(self) -> float:
        return math.pi / 4 * (self.backbone_outer_diameter**2 - self.backbone_inner_diameter**2)

    @property
    def backbone_inertia(self) -> float:
        return math.pi / 64 * (self.backbone_outer_diameter**4 - self.backbone_inner_diameter**4)

    @property
    def body_shear_modulus(self) -> float:
        return self.body_youngs_modulus / (2 * (1 + self.body_poisson_ratio))

    @property
    def backbone_shear_modulus(self) -> float:
        return self.backbone_youngs_modulus / (2 * (1 + self.backbone_poisson_ratio))

    @property
    def tendon_positions(self) -> np.ndarray:
        """r_i in the body frame, one row per tendon (m)."""
        a = np.asarray(self.tendon_angles)
        r = self.tendon_offset if self.tendon_offsets is None else np.asarray(self.tendon_offsets)
        return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)])

    def body_stiffer(self, factor: float) -> RobotParams:
        """A copy whose body section is ``factor`` times as stiff (E1 scaled, or the four
        given stiffnesses of another robot): the model error a load estimate marginalises."""
        if self.section_given:
            return self.replace(**{k: getattr(self, k) * factor for k in SECTION_KEYS})
        return self.replace(body_youngs_modulus=self.body_youngs_modulus * factor)

    def replace(self, **changes: Any) -> RobotParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def with_overrides(self, overrides: dict[str, str] | list[str]) -> RobotParams:
        """Apply ``key=value`` strings (the CLI's ``--set``), keys as in the YAML."""
        if isinstance(overrides, list):
            overrides = dict(parse_override(o) for o in overrides)
        return self.replace(**{k: _coerce(k, v) for k, v in overrides.items()})

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}
        out["tendon_angles"] = list(self.tendon_angles)
        out["gravity"] = list(self.gravity)
        if self.tendon_offsets is not None:
            out["tendon_offsets"] = list(self.tendon_offsets)
        return out


_FIELDS = {f.name: f for f in dataclasses.fields(RobotParams) if f.name != "extra"}


def _coerce(key: str, value: Any) -> Any:
    if key not in _FIELDS:
        msg = f"unknown parameter {key!r}; known: {', '.join(sorted(_FIELDS))}"
        raise ValueError(msg)
    if key in _OPTIONAL and (value is None or (isinstance(value, str)
                                               and value.strip().lower() in _NONE)):
        return None
    if key in ("tendon_angles", "gravity", "tendon_offsets"):
        return _vector(key, value)
    if key == "transition_model":
        return str(value).strip()
    if key == "steps":
        try:
            return int(str(value))
        except ValueError:
            msg = f"steps must be an integer, got {value!r}"
            raise ValueError(msg) from None
    return finite_float(value, key)


def parse_override(text: str) -> tuple[str, str]:
    """Split ``key=value``; raise ValueError naming the text when malformed."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        msg = f"--set expects KEY=VALUE, got {text!r}"
        raise ValueError(msg)
    return key.strip(), value.strip()


def read_yaml_file(path: str | Path) -> Any:
    """The YAML document of a parameter file (robot or node parameters).

    Raises:
        ValueError: unreadable, or not YAML (the message names the file).
    """
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        msg = f"cannot read parameter file {path}: {exc.strerror}"
        raise ValueError(msg) from None
    except yaml.YAMLError as exc:
        msg = f"parameter file {path} is not valid YAML: {exc}"
        raise ValueError(msg) from None


def load_params(path: str | Path | None = None, overrides: dict[str, str] | list[str] | None = None) -> RobotParams:
    """Load robot parameters from YAML (default: the packaged ``tdct_model/data/tdct_paper.yaml``).

    The YAML holds a mapping of the field names above (``tendon_angles`` may be given in
    degrees as ``tendon_angles_deg``). Unknown keys raise ValueError naming them.

    Raises:
        ValueError: unreadable file, unknown key or bad value (the message names the field).
    """
    path = Path(path) if path not in (None, "") else DEFAULT_PARAMS_FILE
    data = read_yaml_file(path)
    if not isinstance(data, dict):
        msg = f"parameter file {path} must hold a mapping, got {type(data).__name__}"
        raise ValueError(msg)
    data = dict(data.get("robot", data))
    if "tendon_angles_deg" in data:
        deg = _vector("tendon_angles_deg", data.pop("tendon_angles_deg"))
        data["tendon_angles"] = tuple(math.radians(a) for a in deg)
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        msg = f"{path}: unknown parameter(s) {', '.join(unknown)}"
        raise ValueError(msg)
    params = RobotParams(**{k: _coerce(k, v) for k, v in data.items()})
    if overrides:
        params = params.with_overrides(overrides)
    return params
