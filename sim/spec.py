"""The run model: everything that defines a run, typed, immutable and validated, in one place.

    s = get_preset("exp1")                         # a preset is a named RunSettings
    s2 = apply(s, {"mu": 0.3, "kd": 50.0})         # a change in the flat vocabulary (SETTINGS)
    diff(s, s2)        -> {"kd": (75.0, 50.0)}     # what changed, by setting name (old, new)
    to_json(s2) / from_json(doc)                   # exact round trip
    run = Timeline(s).then(2.9, s2)                # a run: settings at t = 0 and the changes
    run.settings_at(3.0) == s2

`RunSettings` holds the objects the engine reads (Gains, the surfaces, the friction models, the
task, the sensors), so there is no second description to keep in step. `SETTINGS` is the one
table of the flat names a student types (`forcelab run --set NAME=VALUE`, the API's `set`, a
lesson step's `setup`, the lab's panel, the worker's ChangeSettings message): each entry has its
unit, its rule with the paper's equation, whether it restarts a run, how to read it from a
RunSettings and how to write it. Adding a setting is one entry in that table.

A run is its settings at t = 0 plus a timeline of changes: `Change(t, fields)` holds the fields
of RunSettings that changed at sample time t, with their new values (the part that changed, not
the request text). `Timeline.settings_at(t)` is the one answer to "what was in force at t".
Play, pause, finished and failed are marks of the timeline, not settings.

Adding a setting (e.g. a sensor's parameter): the field on the model that holds it (Sensors,
a friction model, RunSettings itself), then one `Setting(...)` entry in `_settings()` with its
unit, rule, equation, group and restart flag. The CLI's --set, the API's `set`, a lesson's
`setup`, the worker's ChangeSettings, the diff, the JSON and the timeline take it from there;
the panel shows a box for it when its group has a generic form (the Sensors folder does).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Literal

from sim.control.controller import (
    BASELINE_MODELS,
    CONTROLLER_NAMES,
    GAIN_EQUATIONS,
    HEMISPHERES,
    VELOCITIES,
    GainError,
    Gains,
    ModelBased,
)
from sim.control.user import USER_NAME
from sim.engine.plant import INTEGRATORS
from sim.engine.sensors import DELAY_MAX, Sensors
from sim.model.friction import (
    CONTACT_FRICTION_PRESETS,
    ContactFriction,
    CoulombFriction,
    JointFriction,
    LuGreFriction,
    NoFriction,
    PaperFriction,
    Perturbation,
    StribeckFriction,
)
from sim.model.robot import PLANT_NAMES
from sim.model.surfaces import (
    CurvedPlate,
    Plane,
    Sphere,
    Surface,
    concave_slope,
    convex_slope,
    paper_sphere,
    slope_45,
)
from sim.model.trajectory import ForceProfile, Task

#: A first guess for the inverse kinematics of each workspace (elbow up, wrist bent).
Q_GUESS_PLANE = (0.2, 1.5, -0.3, -0.3, -0.5, 0.4)
Q_GUESS_SPHERE = (0.0, 1.2, 0.3, 0.0, 0.8, 0.0)

#: The surfaces of the surface switch: the plate family shares the 45-degree slope's placement.
SURFACE_CHOICES = ("plane", "sphere", "concave plate", "convex plate")
#: Presets that lend their path when the surface family changes (plate <-> sphere).
PATH_DONOR = {"plate": "exp1", "sphere": "exp4"}
#: The plant parameter sets (sim.model.robot.PLANT_SETS, docs/plant_parameters.md): "printed"
#: is Appendix B as printed, "plausible" the set whose masses and inertias a real A465 can have.
PLANT_SETS: tuple[str, ...] = PLANT_NAMES
#: How a run starts (sim.engine.initial): "rest" in contact, at rest, lambda = lambda_d, the
#: holding input held and sigma(0) set so that the controller's first output is it; "zero":
#: V = 0 and every integral zero (the arm drops onto the surface at t = 0).
START_MODES = ("rest", "zero")
CONTACT_MODES = ("bilateral", "unilateral")
GAIN_SETS = ("paper", "lab")


class PresetError(ValueError):
    """An unknown preset or a setting that does not exist or is out of range."""


class SettingError(PresetError):
    """A setting whose value breaks its rule: names the setting, the value and the rule."""

    def __init__(self, name: str, value: object, rule: str) -> None:
        super().__init__(f"{name} = {short_repr(value)} is not allowed: {rule}")
        self.name = name
        self.value = value
        self.rule = rule


def short_repr(value: Any, limit: int = 60) -> str:
    """repr(value), cut to `limit` characters (a refusal never echoes a huge input)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --- the model -------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSettings:
    """One run's settings at one instant, SI units. A preset is a named instance of it.

    The engine reads: T, gains, task, surface, surface_model, friction, joint_friction,
    perturbation, sensors, contact, max_step, alpha, beta, q_guess, duration, n_samples, and
    the controller by name. Constructing one validates every flat setting of SETTINGS (a
    SettingError names the setting, the rule and the paper's equation).
    """

    name: str  # the preset this run starts from
    title: str
    section: str  # where in the paper
    T: float  # sampling time [s], Section 3 (eq. 4: phi_o is integrated at T)
    gains: Gains  # Section 3's gains, eqs. (16)-(46)
    task: Task  # desired path, orientation and force lambda_d(t)
    surface: Surface  # the true surface (the plant)
    surface_model: Surface  # what the controller is told, phi(x) of eq. (5) (differs in exp5)
    friction: ContactFriction = field(default_factory=NoFriction)  # eqs. (50)-(51) and others
    joint_friction: JointFriction = field(default_factory=JointFriction)
    perturbation: Perturbation = field(default_factory=Perturbation)  # tau_p of eq. (1)
    max_step: float = 1e-3  # [s] plant Runge-Kutta step (see tests/test_plant.py convergence)
    alpha: float = 300.0  # Baumgarte, eq. (54) [1/s]
    beta: float = 22500.0  # Baumgarte, eq. (54) [1/s^2]
    tool: str = "tool_finger"  # which end-effector of Fig. 3 the scene shows
    q_guess: tuple[float, ...] = Q_GUESS_PLANE
    settle_time: float = 1.0  # [s] metrics "after settling" start here
    duration_override: float | None = None
    #: The lab's gains where the printed ones do not work on the simulated plant
    #: (Section 4 at T = 10 ms: see Gains.section4_lab); selected by the setting gains=lab.
    lab_gains: Gains | None = None
    gain_set: str = "paper"
    #: The printed gains while the lab's are in use (gains=lab), to go back to (gains=paper).
    paper_gains: Gains | None = None
    controller: str = "paper"  # sim.control.controller.CONTROLLER_NAMES
    sensors: Sensors = field(default_factory=Sensors)  # Section 4: encoders and force sensor
    contact: Literal["bilateral", "unilateral"] = "bilateral"
    #: Which parameter set of the A465 the plant simulates (PLANT_SETS; docs/plant_parameters.md).
    #: The controller never sees it.
    plant: str = "printed"
    start: str = "zero"  # how the run starts (START_MODES, sim.engine.initial)
    #: [rad] the tool turned by this angle about the surface normal at t = 0: an initial
    #: orientation error for eq. (45) to remove (0: the desired orientation).
    orientation_error0: float = 0.0
    #: [m] the tool tip displaced by this distance from the desired start point at t = 0, along
    #: the surface's tangent (R_d(0)'s x axis projected onto the tangent plane), then onto the
    #: true surface: an initial position error, still in contact (0: on the path; Remark 3.1).
    position_error0: float = 0.0
    #: Where the control-observer's velocity comes from (sim.control.observer.VELOCITIES):
    #: "observer", x_hat dot of eqs. (23)-(24) (the paper); "difference", no observer: the
    #: backward difference J(q) (q(k) - q(k-1)) / T of the sampled angles in its place.
    velocity: str = "observer"
    #: Which of +-(eta, eps) the controller takes for dR_n (sim.control.observer.HEMISPHERES):
    #: "positive", eta >= 0 (the lab's rule); "free", the sign the conversion happens to give.
    quaternion_hemisphere: str = "positive"
    #: The computed-torque baseline's gains and the model it believes (controller model_based;
    #: sim.control.baselines). The model-free controllers never read it.
    model_based: ModelBased = field(default_factory=ModelBased)
    #: Changes at set times, the same for every student (a lesson's or a teacher's schedule):
    #: each applied at the sample k = round(t / T), in the run's timeline and events.
    schedule: tuple[Scheduled, ...] = ()
    #: The plant's integrator between samples (sim.engine.plant: "rk4" Runge-Kutta 4, "ab2"
    #: Adams-Bashforth 2, one evaluation per step; tests/test_plant.py checks both).
    integrator: str = "rk4"

    def __post_init__(self) -> None:
        for setting in SETTINGS.values():
            if setting.validated:
                value = setting.get(self)
                if value is not None:
                    setting.check(value)
        if self.n_samples < 1:
            raise SettingError(
                "duration", self.duration, f"the run needs at least one sample of T = {self.T:g} s"
            )

    @property
    def duration(self) -> float:
        return self.task.duration if self.duration_override is None else self.duration_override

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.T))


# --- the flat vocabulary ---------------------------------------------------------------------
Kind = Literal["number", "integer", "vector", "choice", "schedule"]


#: The paper's notation of the settings that have one (Section 3's gains, eqs. 50-54).
SYMBOLS = {
    "Kp": "K_p", "lambda_x": "Λ_x", "lambda_z": "Λ_z", "k_gamma": "K_γ", "k_beta": "K_β",
    "xi1": "ξ₁", "xi2": "ξ₂", "kd": "k_d", "k1": "k₁", "k_eps": "k_ε", "K_D0": "K_D0",
    "K_P0": "K_P0", "mu": "μ", "mu_s": "μ_s", "sigma0": "σ₀", "sigma1": "σ₁", "alpha": "α",
    "beta": "β",
}  # fmt: skip


@dataclass(frozen=True)
class Setting:
    """One flat setting: its name, unit, rule (with the paper's equation) and how it maps.

    `get(s)` reads it from a RunSettings (None: it does not apply to these settings, e.g. mu on
    a frictionless contact); `put(s, v)` returns new settings with the checked value v.
    `restart`: a change starts a new run at t = 0 (one run, one T; one controller).
    `validated`: RunSettings checks the value read back on construction.
    """

    name: str
    kind: Kind
    unit: str
    doc: str
    group: str
    get: Callable[[RunSettings], Any]
    put: Callable[[RunSettings, Any], RunSettings]
    equation: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    positive: bool = False  # lo excluded (> lo) rather than included
    choices: tuple[str, ...] = ()
    restart: bool = False
    validated: bool = True
    step: float | None = None  # a sensible step for a form (panel sliders)
    label: str = ""  # how a form names it ('' : the name), the unit is added
    #: A choice that also takes any name matching this pattern (the controller: a controller
    #: of one's own is named user:<file>:<Class>@<hash>, sim.control.user.USER_NAME).
    open_pattern: str = ""

    @property
    def symbol(self) -> str:
        """The paper's notation for it ('ξ₁', 'K_γ', 'μ'), else its label or name."""
        return SYMBOLS.get(self.name) or self.label or self.name

    @property
    def form_label(self) -> str:
        """'B_v [N s/m]', 'μ': the label of its box in a form, in the paper's notation where it
        has one (symbol), with the unit."""
        return f"{self.symbol} [{self.unit}]" if self.unit else self.symbol

    @property
    def hint(self) -> str:
        """What a form's hint says: what it is, its rule and whether it restarts the run."""
        when = "changing it restarts the run at t = 0" if self.restart else "from the next sample"
        return f"{self.doc}: {self.rule}; {when}"

    @property
    def rule(self) -> str:
        """The rule as a sentence: 'T > 0 and at most 1 [s] (the sampling time, Section 3)'."""
        unit = f" [{self.unit}]" if self.unit else ""
        eq = f", {self.equation}" if self.equation else ""
        if self.kind == "choice":
            return f"one of {', '.join(self.choices)}{eq}"
        if self.kind == "schedule":
            return (
                "a list of changes at set times, e.g. '3.0: mu=0.5; 6.0: "
                "perturbation_amplitude=2' (each applied at the sample nearest its time; only "
                "settings that change without a restart)"
            )
        if self.group == "gains":
            return f"{GAIN_EQUATIONS.get(self.name, self.doc)}{unit}"
        parts = []
        if self.lo > -math.inf:
            parts.append(f"{self.name} {'>' if self.positive else '>='} {self.lo:g}")
        if self.hi < math.inf:
            parts.append(f"at most {self.hi:g}")
        what = " and ".join(parts) or "a finite number"
        if self.kind == "integer":
            what = f"a whole number, {what}"
        return f"{what}{unit} ({self.doc}{eq})"

    def check(self, value: Any) -> Any:
        """The value as this setting holds it (float, int, str or tuple), or SettingError."""
        if self.kind == "choice":
            if self.open_pattern and isinstance(value, str):
                if re.fullmatch(self.open_pattern, value):
                    return value
            if not isinstance(value, str) or value not in self.choices:
                raise SettingError(self.name, value, self.rule)
            return value
        if self.kind == "vector":
            return _gain_value(self.name, value)
        if self.kind == "schedule":
            return parse_schedule(value)
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise SettingError(self.name, value, f"needs a number: {self.rule}")
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError):
            raise SettingError(self.name, value, f"needs a number: {self.rule}") from None
        if not math.isfinite(v):
            raise SettingError(self.name, value, f"must be finite: {self.rule}")
        if v < self.lo or (self.positive and v <= self.lo) or v > self.hi:
            raise SettingError(self.name, value, self.rule)
        if self.kind == "integer":
            if v != int(v):
                raise SettingError(self.name, value, self.rule)
            return int(v)
        return v


# --- a schedule: changes at set times, the same for every student --------------------------
@dataclass(frozen=True)
class Scheduled:
    """One event of a schedule: the flat settings `change` (name, value pairs, SETTINGS' names)
    put in force at t [s], i.e. at the sample k = round(t / T) of every run (live or not)."""

    t: float
    change: tuple[tuple[str, Any], ...]

    def sample(self, T: float) -> int:
        """The sample at which it acts: the one nearest t (the same for every run of this T)."""
        return int(round(self.t / T))

    def text(self) -> str:
        return f"{self.t:g}: " + ", ".join(f"{k}={_value_text(v)}" for k, v in self.change)


def _value_text(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_value_text(x) for x in v) + ")"
    return f"{v:g}" if isinstance(v, float) else str(v)


def schedule_text(schedule: tuple[Scheduled, ...]) -> str:
    """'3: mu=0.5; 6: perturbation_amplitude=2', the form --set schedule=... reads."""
    return "; ".join(e.text() for e in schedule)


def _scalar(raw: str) -> Any:
    raw = raw.strip()
    try:
        return float(raw)
    except ValueError:
        return raw


def _schedule_items(value: Any) -> list[tuple[Any, dict[str, Any]]]:
    """(t, change) pairs of a schedule given as text, a list of tables or Scheduled events."""
    if isinstance(value, str):
        items: list[tuple[Any, dict[str, Any]]] = []
        for part in (p for p in value.split(";") if p.strip()):
            if ":" not in part:
                raise SettingError("schedule", value, "each event reads 't: name=value, ...'")
            t, rest = part.split(":", 1)
            change: dict[str, Any] = {}
            for pair in (p for p in rest.split(",") if p.strip()):
                if "=" not in pair:
                    raise SettingError("schedule", value, f"{pair.strip()!r} is not name=value")
                k, v = pair.split("=", 1)
                change[k.strip()] = _scalar(v)
            items.append((_scalar(t), change))
        return items
    if not isinstance(value, list | tuple):
        raise SettingError("schedule", value, "a list of changes at set times")
    items = []
    for item in value:
        if isinstance(item, Scheduled):
            items.append((item.t, dict(item.change)))
        elif isinstance(item, Mapping):
            change = {k: v for k, v in item.items() if k not in ("at", "t")}
            items.append((item.get("at", item.get("t")), change))
        elif isinstance(item, list | tuple) and len(item) == 2:
            items.append((item[0], dict(item[1])))
        else:
            raise SettingError("schedule", item, "an event is {at = t, name = value, ...}")
    return items


#: The most events a schedule holds (a lesson's or a teacher's: a handful).
SCHEDULE_MAX = 100


def parse_schedule(value: Any) -> tuple[Scheduled, ...]:
    """A schedule, checked: every time finite and >= 0, every name a setting that changes
    without a restart (not the schedule itself), every value by its setting's rule; in time
    order (events at the same time keep their order)."""
    items = _schedule_items(value)
    if len(items) > SCHEDULE_MAX:
        raise SettingError("schedule", f"{len(items)} events", f"at most {SCHEDULE_MAX}")
    out = []
    for t, change in items:
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
            raise SettingError("schedule", t, "an event's time is a number of seconds >= 0")
        if not change:
            raise SettingError("schedule", t, f"the event at t = {t:g} s changes nothing")
        check_names(change)
        pairs = []
        for name, v in change.items():
            setting = SETTINGS[name]
            if setting.restart or setting.kind == "schedule":
                raise SettingError(
                    "schedule", name, f"{name} restarts a run: a schedule cannot change it"
                )
            checked = setting.check(tuple(v) if isinstance(v, list) else v)
            pairs.append((name, checked))
        out.append(Scheduled(float(t), tuple(pairs)))
    return tuple(sorted(out, key=lambda e: e.t))


def _schedule_put(s: RunSettings, schedule: tuple[Scheduled, ...]) -> RunSettings:
    """The schedule, each change tried in order on these settings (a change that does not
    apply, e.g. mu on a frictionless contact, is refused now rather than at its time)."""
    probe = s
    for e in schedule:
        try:
            probe = apply(probe, dict(e.change))
        except (SettingError, GainError) as exc:
            raise SettingError("schedule", e.text(), f"at t = {e.t:g} s: {exc}") from None
    return replace(s, schedule=schedule)


def scheduled_timeline(s: RunSettings, presets: Mapping[str, RunSettings] | None = None) -> Any:
    """The timeline of a run of `s` with its schedule and no other change: each event in force
    from its sample k = round(t / T) (what a student who changes nothing runs, live or not)."""
    out = Timeline(s)
    for e in s.schedule:
        k = e.sample(s.T)
        if k >= s.n_samples:
            break
        new = apply(out.final, dict(e.change), presets)
        # at t = 0 an event is part of the run's start (the live lab starts the run again)
        out = Timeline(new) if k == 0 and not out.changes else out.then(k * s.T, new)
    return out


def _mb_get(part: str) -> Callable[[RunSettings], Any]:
    return lambda s: getattr(s.model_based, part)


def _mb_put(part: str) -> Callable[[RunSettings, Any], RunSettings]:
    return lambda s, v: replace(s, model_based=replace(s.model_based, **{part: v}))


def _gain_value(name: str, value: Any) -> Any:
    """A gain's value as Gains takes it: a number (all entries) or a tuple (GainError if not)."""
    if isinstance(value, list | tuple):
        return tuple(value)
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise GainError(name, value, "needs a number or a list of numbers")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise GainError(name, value, "needs a number or a list of numbers") from None


def _uniform(values: tuple[float, ...]) -> float | tuple[float, ...]:
    """One number when every entry is the same (how a student sets it), else the tuple."""
    return values[0] if values and all(v == values[0] for v in values) else tuple(values)


# Contact friction parameters in the flat vocabulary, per model: flat name -> the model's field.
FRICTION_FIELDS: dict[type, dict[str, str]] = {
    CoulombFriction: {"mu": "mu", "v_smooth": "v_smooth"},
    LuGreFriction: {"mu": "mu_c", "mu_s": "mu_s", "sigma0": "sigma0", "sigma1": "sigma1",
                    "v_s": "v_s"},
    PaperFriction: {"b": "b", "cb": "cb"},
    StribeckFriction: {"mu": "mu_c", "mu_s": "mu_s", "v_s": "v_s", "v_smooth": "v_smooth"},
}  # fmt: skip


def friction_value(friction: ContactFriction, flat: str) -> Any:
    """A contact friction model's parameter by its flat name (mu is LuGre's mu_c), or None
    where the model has no such parameter."""
    name = FRICTION_FIELDS.get(type(friction), {}).get(flat)
    if name is None:
        return None
    value = getattr(friction, name)
    return _uniform(value) if isinstance(value, tuple) else value


def _friction_get(flat: str) -> Callable[[RunSettings], Any]:
    return lambda s: friction_value(s.friction, flat)


def _friction_put(flat: str) -> Callable[[RunSettings, Any], RunSettings]:
    def put(s: RunSettings, value: Any) -> RunSettings:
        allowed = FRICTION_FIELDS.get(type(s.friction), {})
        if flat not in allowed:
            raise SettingError(
                flat,
                value,
                f"does not apply to the {s.friction.name!r} contact friction model"
                f" (it takes: {', '.join(allowed) or 'nothing'})",
            )
        current = getattr(s.friction, allowed[flat])
        v = (value,) * len(current) if isinstance(current, tuple) else value
        return replace(s, friction=replace(s.friction, **{allowed[flat]: v}))  # type: ignore[type-var]

    return put


def _friction_model_put(s: RunSettings, name: str) -> RunSettings:
    return replace(s, friction=CONTACT_FRICTION_PRESETS[name]())  # type: ignore[operator]


def make_surface(choice: str) -> Surface:
    """The surface of a surface-switch choice (SURFACE_CHOICES)."""
    factories: dict[str, Callable[[], Surface]] = {
        "plane": slope_45,
        "sphere": paper_sphere,
        "concave plate": concave_slope,
        "convex plate": convex_slope,
    }
    if choice not in factories:
        raise SettingError("surface", choice, f"one of {', '.join(factories)}")
    return factories[choice]()


def surface_choice(surface: Surface) -> str:
    """The surface-switch choice that names this surface."""
    if isinstance(surface, Sphere):
        return "sphere"
    if isinstance(surface, CurvedPlate):
        return "concave plate" if surface.sag > 0 else "convex plate"
    return "plane"


def surface_family(surface: Surface) -> str:
    return "sphere" if isinstance(surface, Sphere) else "plate"


def _model_of(surface: Surface, knows: str) -> Surface:
    """What the controller is told: the true surface, or a curved plate's flat plane."""
    if knows == "flat" and isinstance(surface, CurvedPlate):
        return surface.flat_model
    return surface


def _surface_model_get(s: RunSettings) -> str:
    """'true' when the controller is told the true surface, 'flat' when it believes a plate is
    flat (exp5), 'other' for a model the vocabulary cannot name."""
    if s.surface_model == s.surface:
        return "true"
    if isinstance(s.surface, CurvedPlate) and s.surface_model == s.surface.flat_model:
        return "flat"
    return "other"


def _surface_put(s: RunSettings, choice: str) -> RunSettings:
    surface = make_surface(choice)
    if surface_family(surface) != surface_family(s.surface):
        raise SettingError(
            "surface",
            choice,
            f"the {surface_family(surface)} needs a path on it: switching between the plate and "
            "the sphere is done with the presets at hand (apply(..., presets=PRESETS))",
        )
    knows = _surface_model_get(s)
    return replace(s, surface=surface, surface_model=_model_of(surface, knows))


def _surface_model_put(s: RunSettings, knows: str) -> RunSettings:
    return replace(s, surface_model=_model_of(s.surface, knows))


def _sag_get(s: RunSettings) -> float | None:
    if isinstance(s.surface, CurvedPlate):
        return s.surface.sag
    return 0.0 if isinstance(s.surface, Plane) else None


def _sag_put(s: RunSettings, sag: float) -> RunSettings:
    base = s.surface
    if not isinstance(base, CurvedPlate | Plane):
        raise SettingError("sag", sag, f"applies to the plate presets, not to {base.name}")
    new: Surface
    if sag == 0.0:
        new = Plane(base.point, base.normal_vector, base.half_size)
    else:
        new = CurvedPlate(base.point, base.normal_vector, sag, base.half_size)
    # the controller keeps what it believed (exp1 with a sag: it still thinks the plate flat)
    return replace(s, surface=new)


def _gain_set_put(s: RunSettings, choice: str) -> RunSettings:
    """gains=lab: the preset's lab gains (the printed ones kept in paper_gains); gains=paper:
    the printed gains back (a preset that never left them keeps its gains)."""
    if choice == "lab":
        if s.lab_gains is None:
            raise SettingError(
                "gains", choice, f"{s.name} has no lab gains: its printed gains work"
            )
        printed = s.gains if s.gain_set == "paper" else s.paper_gains
        return replace(s, gains=s.lab_gains, gain_set="lab", paper_gains=printed)
    if s.gain_set == "lab" and s.paper_gains is not None:
        return replace(s, gains=s.paper_gains, gain_set="paper")
    return replace(s, gain_set="paper")


def _joint_get(part: str) -> Callable[[RunSettings], Any]:
    return lambda s: _uniform(getattr(s.joint_friction, part))


def _joint_put(part: str) -> Callable[[RunSettings, Any], RunSettings]:
    def put(s: RunSettings, v: float) -> RunSettings:
        per_joint: dict[str, Any] = {part: (v,) * 6}
        return replace(s, joint_friction=replace(s.joint_friction, **per_joint))

    return put


def _sensor_get(part: str) -> Callable[[RunSettings], Any]:
    return lambda s: getattr(s.sensors, part)


def _sensor_put(part: str) -> Callable[[RunSettings, Any], RunSettings]:
    return lambda s, v: replace(s, sensors=replace(s.sensors, **{part: v}))


def _field(
    name: str,
) -> tuple[Callable[[RunSettings], Any], Callable[[RunSettings, Any], RunSettings]]:
    return (lambda s: getattr(s, name)), (lambda s, v: replace(s, **{name: v}))


def _gain_setting(name: str) -> Setting:
    # sigma of eq. (31) is in s (the integral of sign(s_1)), s_1 in m/s: K_beta s_1 is a pure
    # number and K_gamma sigma a velocity (eq. 29). The orientation rows read rad for m.
    units = {"Kp": "V s/rad", "lambda_x": "1/s", "lambda_z": "1/s", "k_gamma": "m/s^2",
             "k_beta": "s/m", "kd": "1/s", "k1": "1/s", "k_eps": "1/s", "K_D0": "1/s",
             "K_P0": "1/s^2"}  # fmt: skip
    vector = name in Gains.VECTOR_GAINS
    return Setting(
        name=name,
        kind="vector" if vector else "number",
        unit=units.get(name, ""),
        doc=f"gain {name}",
        group="gains",
        get=lambda s: _uniform(getattr(s.gains, name)) if vector else getattr(s.gains, name),
        put=lambda s, v: replace(s, gains=s.gains.with_values(**{name: v})),
        equation=GAIN_EQUATIONS[name].split(", ", 1)[1],
        validated=False,  # Gains validates itself (GainError names the equation)
    )


def _settings() -> dict[str, Setting]:
    S = Setting
    table = [
        S("controller", "choice", "", "the controller: the paper's control-observer or a "
          "baseline", "controller", *_field("controller"), equation="eqs. (12)-(45)",
          choices=CONTROLLER_NAMES, restart=True, open_pattern=USER_NAME),
        S("gains", "choice", "", "the gain set: as printed or the lab's for T = 10 ms",
          "controller", lambda s: s.gain_set, _gain_set_put, equation="Section 4.1",
          choices=GAIN_SETS, restart=True),
        *[_gain_setting(f.name) for f in fields(Gains)],
        S("T", "number", "s", "the sampling time", "sampling", *_field("T"), "Section 3",
          lo=1e-9, hi=1.0, positive=True, restart=True, step=1e-4),
        S("duration", "number", "s", "how long the run lasts", "sampling",
          lambda s: s.duration, lambda s, v: replace(s, duration_override=v), lo=0.0,
          hi=3600.0, positive=True, restart=True),
        S("max_step", "number", "s", "the plant's longest integration step",
          "plant", *_field("max_step"), lo=1e-9, hi=1.0, positive=True, restart=True),
        S("integrator", "choice", "", "the plant's integrator: rk4 (Runge-Kutta 4) or ab2 "
          "(Adams-Bashforth 2, one evaluation per step)", "plant", *_field("integrator"),
          choices=INTEGRATORS, restart=True),
        S("alpha", "number", "1/s", "Baumgarte's damping of the constraint", "plant",
          *_field("alpha"), "eq. (54)", lo=0.0, hi=1e8, positive=True, restart=True),
        S("beta", "number", "1/s^2", "Baumgarte's stiffness of the constraint", "plant",
          *_field("beta"), "eq. (54)", lo=0.0, hi=1e12, positive=True, restart=True),
        S("plant", "choice", "", "the plant's parameter set (printed: Appendix B as printed; "
          "plausible: masses and inertias a real A465 can have, docs/plant_parameters.md)",
          "plant", *_field("plant"), "Appendix B", choices=PLANT_SETS, restart=True),
        S("start", "choice", "", "how the run starts (rest: in contact, at rest, lambda = "
          "lambda_d, sigma(0) set so the first input holds it; zero: V = 0, integrals zero)",
          "plant", *_field("start"), "sigma of eq. (31), V of eq. (40)", choices=START_MODES,
          restart=True),
        S("orientation_error0", "number", "rad", "the tool turned about the surface normal at "
          "t = 0 (an initial orientation error)", "plant", *_field("orientation_error0"),
          "eq. (45)", lo=-math.pi, hi=math.pi, restart=True, step=0.01,
          label="initial orientation error"),
        S("position_error0", "number", "m", "the tool tip displaced at t = 0 from the desired "
          "start point along the surface's tangent (R_d(0)'s x axis in the tangent plane), still "
          "on the surface, orientation R_d(0) kept (an initial position error)", "plant",
          *_field("position_error0"), "Remark 3.1", lo=-0.1, hi=0.1, restart=True, step=1e-4,
          label="initial position error"),
        S("velocity", "choice", "", "where the controller's velocity comes from: observer (the "
          "paper's x_hat dot, no velocity measured) or difference (no observer: the backward "
          "difference (q(k) - q(k-1)) / T of the sampled angles, mapped by J(q), in its place; the "
          "control-observer only: paper, ref10, quat2)",
          "observer", *_field("velocity"), "eqs. (23)-(24), (37)-(39)", choices=VELOCITIES,
          restart=True),
        S("quaternion_hemisphere", "choice", "", "which of the two unit quaternions +-(eta, "
          "eps) of dR_n the controller uses: positive (eta >= 0, the short way back) or free "
          "(the sign the matrix-to-quaternion conversion happens to give; the control-observer "
          "only)", "observer",
          *_field("quaternion_hemisphere"), "Remark 3.2, eq. (44)", choices=HEMISPHERES,
          restart=True, label="quaternion hemisphere"),
        S("contact", "choice", "", "bilateral (the tool never lifts off) or unilateral",
          "plant", *_field("contact"), "eq. (52)", choices=CONTACT_MODES, restart=True),
        S("surface", "choice", "", "the true surface", "surface",
          lambda s: surface_choice(s.surface), _surface_put, "eq. (5)",
          choices=SURFACE_CHOICES, validated=False),
        S("surface_model", "choice", "", "what the controller is told of the surface: the true "
          "one, or a curved plate believed flat (Experiment 5)", "surface", _surface_model_get,
          _surface_model_put, "eq. (5), Section 4.4", choices=("true", "flat"), validated=False),
        S("sag", "number", "m", "depth of the plate's dish at its rim (< 0: convex)",
          "surface", _sag_get, _sag_put, "Section 4.4", lo=-1.0, hi=1.0, step=1e-4),
        S("friction", "choice", "", "the contact friction model", "friction",
          lambda s: s.friction.name, _friction_model_put, "eqs. (50)-(51)",
          choices=tuple(CONTACT_FRICTION_PRESETS), validated=False),
        S("mu", "number", "", "coefficient of (kinetic) friction", "friction",
          _friction_get("mu"), _friction_put("mu"), lo=0.0, hi=1e6, step=0.01),
        S("mu_s", "number", "", "LuGre's static coefficient of friction", "friction",
          _friction_get("mu_s"), _friction_put("mu_s"), lo=0.0, hi=1e6, step=0.01),
        S("b", "number", "N s/m", "viscous contact friction B_v", "friction",
          _friction_get("b"), _friction_put("b"), "eq. (50)", lo=0.0, hi=1e6, step=0.01,
          label="B_v"),
        S("cb", "number", "N", "Coulomb contact friction B_C", "friction",
          _friction_get("cb"), _friction_put("cb"), "eq. (51)", lo=0.0, hi=1e6, step=0.01,
          label="B_C"),
        S("v_smooth", "number", "m/s", "speed below which Coulomb's sign is smoothed",
          "friction", _friction_get("v_smooth"), _friction_put("v_smooth"), lo=0.0, hi=1e6),
        S("sigma0", "number", "1/m", "LuGre's bristle stiffness per newton", "friction",
          _friction_get("sigma0"), _friction_put("sigma0"), lo=0.0, hi=1e12),
        S("sigma1", "number", "s/m", "LuGre's bristle damping per newton", "friction",
          _friction_get("sigma1"), _friction_put("sigma1"), lo=0.0, hi=1e6),
        S("v_s", "number", "m/s", "LuGre's Stribeck velocity", "friction",
          _friction_get("v_s"), _friction_put("v_s"), lo=0.0, hi=1e6, positive=True),
        S("joint_viscous", "number", "N m s/rad", "extra viscous friction at every joint",
          "friction", _joint_get("viscous"), _joint_put("viscous"), "Appendix B", lo=0.0,
          hi=1e4, step=0.1, label="joint viscous"),
        S("joint_coulomb", "number", "N m", "extra Coulomb friction at every joint",
          "friction", _joint_get("coulomb"), _joint_put("coulomb"), "Appendix B", lo=0.0,
          hi=1e4, step=0.1, label="joint Coulomb"),
        S("perturbation_amplitude", "number", "N m", "amplitude of the perturbation tau_p at "
          "every joint", "friction", lambda s: _uniform(s.perturbation.amplitude),
          lambda s, v: replace(s, perturbation=replace(s.perturbation, amplitude=(v,) * 6)),
          "eq. (1), Remark 2.1", lo=0.0, hi=1e4, step=0.1, label="perturbation"),
        S("perturbation_frequency", "number", "Hz", "frequency of the perturbation tau_p",
          "friction", lambda s: s.perturbation.frequency,
          lambda s, v: replace(s, perturbation=replace(s.perturbation, frequency=v)),
          "eq. (1), Remark 2.1", lo=0.0, hi=1e4, positive=True, step=0.1,
          label="perturbation f"),
        S("force_noise", "number", "N", "standard deviation of white noise on the measured "
          "contact force", "sensors", _sensor_get("force_noise"), _sensor_put("force_noise"),
          "Section 4", lo=0.0, hi=1e4, step=0.1, label="force noise"),
        S("encoder_resolution", "number", "rad", "quantisation of the measured joint angles",
          "sensors", _sensor_get("encoder_resolution"), _sensor_put("encoder_resolution"),
          "Section 4", lo=0.0, hi=1.0, step=1e-5, label="encoder resolution"),
        S("force_filter", "number", "s", "time constant of the force sensor's low-pass filter "
          "(0: none)", "sensors", _sensor_get("force_filter"), _sensor_put("force_filter"),
          "Section 4", lo=0.0, hi=10.0, step=1e-3, label="force filter"),
        S("sensor_seed", "integer", "", "seed of the force sensor's noise", "sensors",
          _sensor_get("seed"), _sensor_put("seed"), lo=0, hi=2**32 - 1, step=1,
          label="noise seed"),
        S("sensor_delay", "integer", "samples", "transport delay: q and lambda reach the "
          "controller this many samples late", "sensors", _sensor_get("delay"),
          _sensor_put("delay"), "Section 4", lo=0, hi=DELAY_MAX, step=1, label="delay"),
        # The computed-torque baseline (controller model_based, sim/control/baselines.py):
        # a_ref = pdd_d + k_v (pd_d - pd) + k_x e + k_xi integral(e), e the pose error;
        # lambda_c = lambda_d - k_f (lambda - lambda_d) - k_i integral(lambda - lambda_d).
        S("mb_kx", "number", "1/s^2", "model-based baseline: stiffness k_x of its pose PD "
          "(a_ref = ... + k_x e; sqrt(k_x) is its bandwidth)", "baseline", _mb_get("kx"),
          _mb_put("kx"), "computed torque, sim/control/baselines.py", lo=0.0, hi=1e9,
          step=100.0, label="k_x"),
        S("mb_kv", "number", "1/s", "model-based baseline: damping k_v of its pose PD "
          "(a_ref = ... + k_v (pd_d - pd); 2 sqrt(k_x): critically damped)", "baseline",
          _mb_get("kv"), _mb_put("kv"), "computed torque", lo=0.0, hi=1e6, step=1.0,
          label="k_v"),
        S("mb_kxi", "number", "1/s^3", "model-based baseline: integral action k_xi on its pose "
          "error (a_ref = ... + k_xi integral(e); 0: none; stable below k_v k_x)", "baseline",
          _mb_get("k_xi"), _mb_put("k_xi"), "computed torque", lo=0.0, hi=1e12, step=100.0,
          label="k_xi"),
        S("mb_kf", "number", "", "model-based baseline: force feedback k_f (lambda_c = "
          "lambda_d - k_f (lambda - lambda_d) - ...)", "baseline", _mb_get("k_f"),
          _mb_put("k_f"), "computed torque", lo=0.0, hi=1e4, step=0.1, label="k_f"),
        S("mb_ki", "number", "1/s", "model-based baseline: force integral k_i (lambda_c = ... "
          "- k_i integral(lambda - lambda_d))", "baseline", _mb_get("k_i"), _mb_put("k_i"),
          "computed torque", lo=0.0, hi=1e6, step=1.0, label="k_i"),
        S("mb_model", "choice", "", "model-based baseline: the parameter set its H, C, D, g "
          "come from (plant: the plant's own, exact; printed or plausible: that set of "
          "Appendix B whatever the plant is)", "baseline", _mb_get("model"), _mb_put("model"),
          "Appendix B, docs/plant_parameters.md", choices=BASELINE_MODELS, label="its model"),
        S("mb_mass_scale", "number", "", "model-based baseline: the factor on every link's "
          "mass and inertia it believes (1: as in its model; a model error otherwise)",
          "baseline", _mb_get("mass_scale"), _mb_put("mass_scale"), "Appendix B, Table IV",
          lo=0.0, hi=100.0, positive=True, step=0.1, label="mass and inertia factor"),
        S("schedule", "schedule", "", "changes at set times, the same for every student (a "
          "lesson's or a teacher's)", "schedule", lambda s: s.schedule, _schedule_put,
          "the run's timeline", restart=True),
    ]  # fmt: skip
    return {s.name: s for s in table}


SETTINGS: dict[str, Setting] = _settings()
#: The names of the flat vocabulary, in the order a change applies them.
SETTING_NAMES = tuple(SETTINGS)
GAIN_NAMES = tuple(f.name for f in fields(Gains))


def check_names(change: Iterable[str]) -> None:
    unknown = sorted(set(change) - set(SETTINGS))
    if unknown:
        raise PresetError(
            f"unknown setting(s) {', '.join(unknown)}; settings are: {', '.join(SETTINGS)}"
        )


def apply(
    s: RunSettings,
    change: Mapping[str, Any],
    presets: Mapping[str, RunSettings] | None = None,
) -> RunSettings:
    """New settings with a flat change applied, in SETTINGS' order (a model before its mu).

    Every value is checked by its setting's rule (SettingError, or GainError for a gain).
    `presets`: the catalogue that lends a path when the surface changes between the plate and
    the sphere (PATH_DONOR); without it such a switch is refused.
    """
    check_names(change)
    out = s
    for name, setting in SETTINGS.items():
        if name not in change:
            continue
        value = setting.check(change[name])
        if name == "surface" and presets is not None:
            out = _switch_family(out, value, presets)
        try:
            out = setting.put(out, value)
        except (SettingError, GainError):
            raise
        except ValueError as exc:  # a model's own rule (e.g. a plate's sag below its size)
            raise SettingError(name, value, str(exc)) from None
    return out


def _switch_family(s: RunSettings, choice: str, presets: Mapping[str, RunSettings]) -> RunSettings:
    """The plate <-> sphere switch: the new surface's path from the preset that has one."""
    surface = make_surface(choice)
    family = surface_family(surface)
    if family == surface_family(s.surface):
        return s
    home = presets.get(s.name)
    donor = home if home is not None and surface_family(home.surface) == family else None
    donor = donor or presets[PATH_DONOR[family]]
    return replace(
        s, surface=surface, surface_model=surface, task=donor.task, q_guess=donor.q_guess
    )


def values(s: RunSettings) -> dict[str, Any]:
    """Every flat setting's value (None where it does not apply), in SETTINGS' order."""
    return {name: setting.get(s) for name, setting in SETTINGS.items()}


def diff(a: RunSettings, b: RunSettings) -> dict[str, tuple[Any, Any]]:
    """The flat settings that differ between a and b: name -> (old, new), in SETTINGS' order.

    Fields that no flat name reaches (the task, a surface the vocabulary cannot name) are
    listed under their field name (see field_diff)."""
    va, vb = values(a), values(b)
    out: dict[str, tuple[Any, Any]] = {k: (va[k], vb[k]) for k in va if va[k] != vb[k]}
    for name in field_diff(a, b):
        if name in ("task", "q_guess", "name", "title", "section", "tool", "settle_time",
                    "lab_gains"):  # fmt: skip
            out[name] = (getattr(a, name), getattr(b, name))
    return out


def field_diff(a: RunSettings, b: RunSettings) -> dict[str, Any]:
    """The fields of RunSettings whose values differ: field name -> b's value."""
    names = [f.name for f in fields(RunSettings)]
    return {n: getattr(b, n) for n in names if getattr(a, n) != getattr(b, n)}


def restarts(a: RunSettings, b: RunSettings) -> list[str]:
    """The settings that changed from a to b and need a new run at t = 0 (restart=True), plus a
    surface family switch (a new path)."""
    names = [n for n in diff(a, b) if n in SETTINGS and SETTINGS[n].restart]
    if surface_family(a.surface) != surface_family(b.surface) or a.task != b.task:
        names.append("surface" if "surface" not in names else "task")
    return names


# --- JSON ------------------------------------------------------------------------------------
def _codec_types() -> dict[str, type]:
    """Every class a RunSettings may hold, by name (subclasses found as they are defined)."""
    out: dict[str, type] = {}
    todo: list[type] = [RunSettings, Gains, Sensors, JointFriction, Perturbation, ForceProfile,
                        ContactFriction, Surface, Task, ModelBased, Scheduled]  # fmt: skip
    while todo:
        cls = todo.pop()
        if is_dataclass(cls):
            out[cls.__name__] = cls
        todo.extend(cls.__subclasses__())
    return out


def encode(value: Any) -> Any:
    """A value of RunSettings as JSON: dataclasses as {"type": ..., field: ...}, tuples as lists."""
    if is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {"type": type(value).__name__}
        for f in fields(value):
            if f.init:
                out[f.name] = encode(getattr(value, f.name))
        return out
    if isinstance(value, tuple | list):
        return [encode(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        raise SettingError("value", value, "JSON holds finite numbers only")
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"cannot encode {type(value).__name__} in a run's settings")


def decode(doc: Any, types: Mapping[str, type] | None = None) -> Any:
    """The inverse of encode (lists become tuples); only the model's own classes are built."""
    types = _codec_types() if types is None else types
    if isinstance(doc, dict):
        name = doc.get("type")
        cls = types.get(name) if isinstance(name, str) else None
        if cls is None:
            raise PresetError(f"settings JSON: unknown type {short_repr(name)}")
        known = {f.name for f in fields(cls) if f.init}
        extra = sorted(set(doc) - known - {"type"})
        if extra:
            raise PresetError(f"settings JSON: {name} has no field(s) {', '.join(extra)}")
        kwargs = {k: decode(v, types) for k, v in doc.items() if k != "type"}
        try:
            return cls(**kwargs)
        except TypeError as exc:
            raise PresetError(f"settings JSON: {name}: {exc}") from None
    if isinstance(doc, list):
        return tuple(decode(v, types) for v in doc)
    return doc


def to_json(s: RunSettings) -> dict[str, Any]:
    """The settings as plain JSON data (json.dumps of it round-trips exactly)."""
    out: dict[str, Any] = encode(s)
    return out


def from_json(doc: Any) -> RunSettings:
    """RunSettings from to_json's data, validated (PresetError naming what is wrong)."""
    s = decode(doc)
    if not isinstance(s, RunSettings):
        raise PresetError("settings JSON: not a RunSettings")
    return s


# --- a run: settings at t = 0 and a timeline of changes ---------------------------------------
#: [s] sample times are k T in floating point: a change at t is in force at t.
TIME_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Change:
    """The fields of RunSettings that changed at sample time t [s], with their new values."""

    t: float
    fields: Mapping[str, Any]


@dataclass(frozen=True)
class Mark:
    """Something that happened with time and is not a setting: play, pause, finished, failed."""

    t: float
    kind: str
    detail: Mapping[str, Any] = field(default_factory=dict)


TIMELINE_MARKS = frozenset({"play", "pause", "finished", "failed"})


@dataclass(frozen=True)
class Timeline:
    """A run: its settings at t = 0, the changes in time order, and the marks (play, pause...)."""

    initial: RunSettings
    changes: tuple[Change, ...] = ()
    marks: tuple[Mark, ...] = ()

    def settings_at(self, t: float) -> RunSettings:
        """The settings in force at time t [s] (a change at t is in force at t)."""
        s = self.initial
        for c in self.changes:
            if c.t > t + TIME_TOLERANCE:
                break
            s = replace(s, **dict(c.fields))
        return s

    @property
    def final(self) -> RunSettings:
        return self.settings_at(math.inf)

    def then(self, t: float, new: RunSettings) -> Timeline:
        """This timeline with the settings `new` in force from t on (nothing if nothing changed).

        Raises PresetError for t before the last change (a timeline only grows forward)."""
        if self.changes and t < self.changes[-1].t - TIME_TOLERANCE:
            raise PresetError(f"a change at t = {t:g} s comes before the last one")
        changed = field_diff(self.final, new)
        if not changed:
            return self
        return replace(self, changes=(*self.changes, Change(float(t), changed)))

    def mark(self, t: float, kind: str, **detail: Any) -> Timeline:
        return replace(self, marks=(*self.marks, Mark(float(t), kind, dict(detail))))

    def shown(self) -> list[tuple[float, dict[str, tuple[Any, Any]]]]:
        """Each change as a student reads it: (t, {setting: (old, new)}) in the flat names."""
        out = []
        s = self.initial
        for c in self.changes:
            new = replace(s, **dict(c.fields))
            out.append((c.t, diff(s, new)))
            s = new
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "initial": to_json(self.initial),
            "changes": [
                {"t": c.t, "fields": {k: encode(v) for k, v in c.fields.items()}}
                for c in self.changes
            ],
            "marks": [{"t": m.t, "kind": m.kind, "detail": dict(m.detail)} for m in self.marks],
        }

    @classmethod
    def from_json(cls, doc: Any) -> Timeline:
        """A timeline from to_json's data; PresetError naming what is wrong."""
        if not isinstance(doc, dict) or "initial" not in doc:
            raise PresetError("timeline JSON: needs {initial, changes, marks}")
        initial = from_json(doc["initial"])
        known = {f.name for f in fields(RunSettings) if f.init}
        changes = []
        for c in doc.get("changes") or []:
            if not isinstance(c, dict) or not isinstance(c.get("t"), int | float):
                raise PresetError("timeline JSON: a change needs {t, fields}")
            raw = c.get("fields")
            if not isinstance(raw, dict) or not set(raw) <= known:
                raise PresetError(f"timeline JSON: the change at t = {c['t']} names no field")
            changes.append(Change(float(c["t"]), {k: decode(v) for k, v in raw.items()}))
        marks = []
        for m in doc.get("marks") or []:
            if not isinstance(m, dict) or not isinstance(m.get("t"), int | float):
                raise PresetError("timeline JSON: a mark needs {t, kind}")
            marks.append(Mark(float(m["t"]), str(m.get("kind", "")), dict(m.get("detail") or {})))
        out = cls(initial, tuple(changes), tuple(marks))
        out.final  # every state on the way is validated by RunSettings  # noqa: B018
        return out


def describe(name: str, value: Any) -> str:
    """A setting's value as a student reads it: 'mu = 0.3', 'T = 0.01 s', 'friction = lugre'."""
    setting = SETTINGS.get(name)
    unit = f" {setting.unit}" if setting is not None and setting.unit else ""
    if isinstance(value, float):
        return f"{name} = {value:.4g}{unit}"
    if isinstance(value, tuple) and all(isinstance(v, int | float) for v in value):
        return f"{name} = ({', '.join(f'{v:.4g}' for v in value)}){unit}"
    if name == "schedule" and isinstance(value, tuple):
        return f"schedule = {schedule_text(value) or 'none'}"
    if is_dataclass(value):
        return f"{name} changed"
    return f"{name} = {value}{unit}"


__all__ = [
    "SETTINGS",
    "SETTING_NAMES",
    "SURFACE_CHOICES",
    "Change",
    "Mark",
    "PresetError",
    "Scheduled",
    "RunSettings",
    "Setting",
    "SettingError",
    "Timeline",
    "apply",
    "diff",
    "field_diff",
    "from_json",
    "make_surface",
    "parse_schedule",
    "scheduled_timeline",
    "schedule_text",
    "surface_choice",
    "to_json",
    "values",
]
