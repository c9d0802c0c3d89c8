"""The control panel of one client: controls that post messages, status and live traces.

Callbacks never touch the loop. Each one validates its value with sim's own rules (Gains,
with_overrides) on immutable objects (the latest snapshot's settings), shows a refusal next to
the control and puts the previous value back, or posts a message to the session's Inbox: every
change of a setting is one ChangeSettings in the flat vocabulary of sim.spec.SETTINGS, whose
entries also give each box its label, unit, hint and step. Values
the server sets itself (after a preset is loaded, ...) arrive through `show(snapshot)`; viser
calls update callbacks for those too, with `event.client` None, and the callbacks ignore them.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import viser

from app.controllers.library import ControllerLibrary
from app.lab import messages as m
from app.lab.live import World
from app.lab.pacing import DEFAULT_SPEED, SPEEDS
from app.lab.snapshot import Snapshot
from app.lab.teacher_schedule import ScheduleState, TeacherSchedule
from app.runs.replay import (
    REPLAY_SPEEDS,
    Comparison,
    OrientationError,
    ReplayClock,
    ReplayError,
    ReplayPlayer,
    RunSource,
    StoredRun,
    list_label,
    load_run,
)
from app.runs.store import count, decimation_text
from app.ui.look import GRAPHICS, PageLook
from app.ui.plots import (
    CONTROL_WIDTH,
    LEGEND,
    T_SERIES,
    PlotsPanel,
    axes_style,
    frame_memo,
    mark_series,
    series_style,
    y_scales,
)
from app.ui.plots import PLOT_HEIGHT as PLOT_HEIGHT
from app.ui.scene import LabScene
from app.ui.send import set_markdown
from app.ui.sliding_plots import SlidingPlots
from app.ui.text import md_body, md_lines, md_text
from sim.control.controller import CONTROLLER_NAMES, GAIN_EQUATIONS, GainError, Gains
from sim.engine.runner import Event
from sim.experiments import PRESETS, Preset, PresetError, with_overrides
from sim.model.friction import CONTACT_FRICTION_PRESETS, ContactFriction
from sim.spec import SETTINGS, Scheduled, diff, friction_value, schedule_text, surface_choice
from sim.study.style import GAIN_SYMBOLS, PROJECTOR_FONT, PROJECTOR_WIDTH

log = logging.getLogger(__name__)

#: The gain sliders, grouped by the part of the controller they tune (Section 3).
GAIN_GROUPS: dict[str, tuple[str, ...]] = {
    "observer": ("kd", "lambda_z"),
    "position": ("lambda_x", "Kp"),
    "force": ("xi1", "xi2"),
    "orientation": ("k_eps",),
    "integral": ("k_gamma", "k_beta", "k1"),
}
#: Slider ranges over log10 of each gain (every range spans decades). Section 4.1 and Section 5
#: values are both inside; k_gamma and k_beta may also be typed as 0 (Remark 5.1).
GAIN_LOG10_RANGE: dict[str, tuple[float, float]] = {
    "kd": (0.0, 5.0),
    "lambda_z": (0.0, 5.0),
    "lambda_x": (0.0, 5.0),
    "Kp": (-2.0, 2.0),
    "xi1": (-1.0, 3.0),
    "xi2": (-7.0, 3.0),
    "k_eps": (-5.0, 3.0),
    "k_gamma": (-4.0, 2.0),
    "k_beta": (-3.0, 3.0),
    "k1": (-5.0, 2.0),
}
LOG10_STEP = 0.01
#: Live plot redraws per second at most while a run plays (each redraws 3 to 7 charts in the
#: page; the scene keeps the display rate).
PLOT_HZ = 10.0
#: Sampling times offered [s] (label -> T).
SAMPLING_TIMES: dict[str, float] = {
    "10 ms": 1e-2,
    "5 ms": 5e-3,
    "2 ms": 2e-3,
    "1 ms": 1e-3,
    "0.5 ms": 5e-4,
    "0.2 ms": 2e-4,
    "0.1 ms": 1e-4,
}
FRICTION_MODELS = tuple(CONTACT_FRICTION_PRESETS)
#: The settings of the Sensors folder: every entry of sim.spec.SETTINGS in the group "sensors"
#: (a new sensor setting in the table is a new box here).
SENSOR_SETTINGS = tuple(name for name, s in SETTINGS.items() if s.group == "sensors")
#: The settings of the Baseline form: the computed-torque baseline's gains and model (the
#: group "baseline" of sim.spec.SETTINGS; they act with controller model_based only).
BASELINE_SETTINGS = tuple(name for name, s in SETTINGS.items() if s.group == "baseline")
#: The choices of the Plant folder: every choice of sim.spec.SETTINGS in the groups "plant" (the
#: parameter set, how the run starts, the contact) and "observer" (the controller's velocity,
#: its quaternion's hemisphere); each restarts the run at t = 0.
PLANT_CHOICES = tuple(
    name for name, s in SETTINGS.items() if s.group in ("plant", "observer") and s.kind == "choice"
)
#: The Plant folder's "Start off the path" form: the initial errors a run starts with (Remark
#: 3.1's y(0) != 0, eq. (45)'s initial orientation error); each restarts the run at t = 0.
START_SETTINGS = ("position_error0", "orientation_error0")


def set_value(handle: Any, value: object) -> None:
    """handle.value = value (viser's setter takes more types than its getter; mypy cannot tell)."""
    handle.value = value


def bind(handle: Any, callback: Callable[[viser.GuiEvent], Any]) -> None:
    """Call `callback` (sync or async) on the browser's input: a button's click, another
    control's update."""
    if isinstance(handle, viser.GuiButtonHandle):
        handle.on_click(callback)
    else:
        handle.on_update(callback)


def fmt_gain(value: object) -> str:
    """A gain as the text box shows it: one number, or six if the entries differ."""
    if isinstance(value, tuple):
        if all(v == value[0] for v in value):
            return f"{value[0]:.4g}"
        return ", ".join(f"{v:.4g}" for v in value)
    return f"{float(value):.4g}"  # type: ignore[arg-type]


#: Longest text a gain box takes (six numbers in full precision fit many times over).
MAX_GAIN_TEXT = 200


def parse_gain(text: str) -> float | tuple[float, ...]:
    """'20', '1e-5' or six comma-separated numbers; ValueError otherwise."""
    if not isinstance(text, str):
        raise ValueError("needs a number")
    if len(text) > MAX_GAIN_TEXT:
        raise ValueError(f"too long ({len(text)} characters; at most {MAX_GAIN_TEXT})")
    parts = [p.strip() for p in text.strip("()[] ").split(",") if p.strip()]
    if not parts:
        raise ValueError("needs a number")
    numbers = tuple(float(p) for p in parts)
    return numbers[0] if len(numbers) == 1 else numbers


# --- the checks behind the panel's callbacks: pure functions of the value sent ---------------
def check_gain(name: str, value: object) -> float | tuple[float, ...]:
    """value if sim's rule for gain `name` allows it (Gains), else GainError naming the equation.

    Returns the value as posted (a number, or six), never a non-finite one.
    """
    Gains.section5().with_values(**{name: value})  # GainError: names the gain and the rule
    if isinstance(value, tuple | list):
        return tuple(float(v) for v in value)
    return float(value)  # type: ignore[arg-type]


def gain_from_text(name: str, text: str) -> float | tuple[float, ...]:
    """What Enter in the gain box of `name` posts: parse_gain then check_gain.

    ValueError ('not a number') or GainError (the paper's rule), each with a message.
    """
    try:
        value = parse_gain(text)
    except ValueError as exc:
        shown = text if isinstance(text, str) and len(text) <= 40 else f"{str(text)[:37]}..."
        raise ValueError(f"{name}: {shown!r} is not a number (or six numbers): {exc}") from None
    return check_gain(name, value)


def gain_from_slider(name: str, log10_value: object) -> float:
    """What the log10 slider of `name` posts (4 significant digits); ValueError outside its
    range (a client may send any number), GainError if sim refuses it."""
    lo, hi = GAIN_LOG10_RANGE[name]
    if isinstance(log10_value, bool) or not isinstance(log10_value, int | float):
        raise ValueError(f"log10 {name}: {str(log10_value)[:40]!r} is not a number")
    try:
        v = float(log10_value)
    except OverflowError:
        v = math.inf
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"log10 {name} = {v:g} is outside the slider's range [{lo:g}, {hi:g}]")
    value = float(f"{10.0**v:.4g}")
    check_gain(name, value)
    return value


def pick(options: dict[str, Any], choice: object, what: str) -> Any:
    """options[choice] for a dropdown's value; ValueError naming the options otherwise."""
    if not isinstance(choice, str) or choice not in options:
        raise ValueError(f"{what}: {str(choice)[:40]!r} is not one of {', '.join(options)}")
    return options[choice]


def friction_overrides(
    model: str,
    mu: object,
    b: object,
    cb: object,
    joint_viscous: object,
    joint_coulomb: object,
    amplitude: object,
    frequency: object,
) -> dict[str, Any]:
    """The with_overrides settings of the Friction form (the parameters the model takes)."""
    if not isinstance(model, str) or model not in CONTACT_FRICTION_PRESETS:
        raise PresetError(
            f"unknown friction model {str(model)[:40]!r}; "
            f"choose one of {', '.join(FRICTION_MODELS)}"
        )
    defaults = friction_params(CONTACT_FRICTION_PRESETS[model]())  # type: ignore[operator]
    out: dict[str, Any] = {"friction": model}
    if defaults["mu"] is not None:
        out["mu"] = mu
    if defaults["b"] is not None:
        out.update(b=b, cb=cb)
    out.update(
        joint_viscous=joint_viscous,
        joint_coulomb=joint_coulomb,
        perturbation_amplitude=amplitude,
        perturbation_frequency=frequency,
    )
    return out


def check_world(preset: Preset, overrides: dict[str, Any]) -> Preset:
    """The preset with the Friction form's settings (sim's with_overrides rules), or
    PresetError / ValueError with a message naming the setting."""
    return with_overrides(preset, overrides)


def _gain_value(value: object) -> float | tuple[float, ...]:
    """A gain as parse_gain reads its box: one number if all entries are equal."""
    if isinstance(value, tuple):
        return float(value[0]) if all(v == value[0] for v in value) else tuple(value)
    return float(value)  # type: ignore[arg-type]


def _first(value: object) -> float:
    return float(value[0]) if isinstance(value, tuple) else float(value)  # type: ignore[arg-type]


def _t_label(T: float) -> str:
    for label, value in SAMPLING_TIMES.items():
        if math.isclose(value, T, rel_tol=1e-9):
            return label
    return f"{T * 1e3:g} ms"


def friction_params(f: ContactFriction) -> dict[str, float | None]:
    """mu, B_v, B_C of a model where they apply (None where not), as sim.spec names them."""
    out: dict[str, float | None] = {}
    for key in ("mu", "b", "cb"):
        value = friction_value(f, key)
        out[key] = None if value is None else float(value[0] if isinstance(value, tuple) else value)
    return out


def setting_number(gui: Any, name: str, initial: float) -> Any:
    """A number box for a setting of sim.spec.SETTINGS: its label, unit, bound, step and hint."""
    s = SETTINGS[name]
    kwargs: dict[str, Any] = {"hint": s.hint}
    if math.isfinite(s.lo):
        kwargs["min"] = s.lo
    if s.step is not None:
        kwargs["step"] = s.step
    return gui.add_number(s.form_label, initial, **kwargs)


def setting_choice(gui: Any, name: str, initial: str) -> Any:
    """A dropdown for a choice of sim.spec.SETTINGS: its label, choices and hint."""
    s = SETTINGS[name]
    return gui.add_dropdown(s.form_label, s.choices, initial_value=initial, hint=s.hint)


def settings_change(before: Preset, asked: dict[str, Any]) -> dict[str, Any]:
    """What of a form's settings differs from those in force (validated by sim: PresetError,
    GainError), as one flat change; {} when nothing would change."""
    after = with_overrides(before, asked)
    return {k: new for k, (_, new) in diff(before, after).items() if k in SETTINGS and k in asked}


#: Projector mode's type: the page's root font size (every rem of viser's and Mantine's styles
#: follows it) PROJECTOR_FONT times viser's own (92.5 % of the browser's, viser's App.css.ts),
#: and the control panel a little wider for the larger type.
VISER_ROOT_FONT = 92.5  # [%]
PROJECTOR_CSS = (
    f"<style>html:root {{ font-size: {VISER_ROOT_FONT * PROJECTOR_FONT:.4g}% !important; }}</style>"
)
PROJECTOR_CONTROL_WIDTH = round(CONTROL_WIDTH * 1.2)


#: Why a viewer's control is refused in lecture mode.
LECTURE_REFUSAL = (
    "⚠ lecture mode: only the teacher controls the shared run (enter the teacher token "
    "below); replays and comparisons under Replay & compare are yours"
)


class LabPanel:
    """The GUI of one client; posts to `inbox`, shows snapshots.

    `gate` (lecture mode): None while this client may control the loop, else why not. Loop
    controls are then disabled in the page and refused here if a message comes anyway.
    `check_token` (lecture mode): whether a typed teacher token is right; `on_teacher` is told
    when this client becomes the teacher.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        inbox: m.Inbox,
        scene: LabScene,
        *,
        gate: Callable[[], str | None] | None = None,
        check_token: Callable[[str], bool] | None = None,
        on_teacher: Callable[[], None] | None = None,
        controllers: ControllerLibrary | None = None,
        schedule: TeacherSchedule | None = None,
    ) -> None:
        self.client = client
        self.inbox = inbox
        #: the teacher's schedule (serve --schedule FILE), shown under Run; None: none
        self.schedule = schedule
        self._schedule_shown: tuple[int, int, str] | None = None
        #: controllers of one's own offered in the Controller list (serve --controllers DIR)
        self.controllers = controllers
        self.scene = scene
        self.gate = gate
        self.check_token = check_token
        self.on_teacher = on_teacher
        self.snap: Snapshot | None = None
        self._settings_version = -1
        self.replaying = False  # the Replay panel shows a stored run: the live plots rest
        self.on_redraw: Callable[[], None] | None = None  # show the current frame again
        self.on_saved: Callable[[], None] | None = None  # a run was stored from this loop
        self.on_replot: Callable[[], None] | None = None  # the replay's plots, new axes
        self._saved_seen = ""
        #: The recent events last shown and their text (made again only when they change).
        self._events_text: tuple[tuple[Event, ...], str] = ((), "")
        gui = client.gui
        self.status = gui.add_markdown("**ForceLab** starting ...")
        self.note = gui.add_markdown("")
        self.lecture_md = gui.add_markdown("")
        self.token: viser.GuiTextHandle | None = None
        if check_token is not None:
            self.lecture_md.content = (
                "**Lecture mode**: everyone watches one shared run; the teacher controls it."
            )
            # behind a closed folder: the students of a lecture need not see it
            with gui.add_folder("Teacher", expand_by_default=False) as self.teacher_folder:
                self.token = gui.add_text(
                    "Teacher token",
                    "",
                    hint="the token printed when the server started; it makes this page the "
                    "teacher",
                )
                self.token_submit = gui.add_button("I am the teacher", icon=viser.Icon.KEY)

        with gui.add_folder("Run"):
            self.preset = gui.add_dropdown("Preset", tuple(PRESETS), initial_value="exp1")
            self.title = gui.add_markdown("")
            self.schedule_md = gui.add_markdown("")  # the teacher's schedule, if there is one
            self.gain_set = gui.add_dropdown(
                "Gain set",
                ("lab", "paper"),
                initial_value="paper",
                hint="Section 4 presets: paper = Section 4.1's gains as printed (they run the "
                "plausible plant, docs/plant_parameters.md); lab = this lab's set tuned for the "
                "printed plant, which diverges on the plausible one",
            )
            self.controller = gui.add_dropdown(
                "Controller",
                CONTROLLER_NAMES,
                initial_value="paper",
                hint="paper: the control-observer of Section 3; ref10: the observer of ref. [10]; "
                "quat2: the orientation loop of eq. (46); model_based: computed torque with the "
                "full model (ignores these gains)",
            )
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.step = gui.add_button(
                "Step",
                icon=viser.Icon.PLAYER_TRACK_NEXT,
                hint="advance one sample T, then stay paused",
            )
            self.reset = gui.add_button(
                "Reset",
                icon=viser.Icon.REFRESH,
                hint="t = 0 again, with the settings as they are now",
            )
            self.speed = gui.add_dropdown(
                "Speed",
                tuple(SPEEDS),
                initial_value=DEFAULT_SPEED,
                hint="real-time factor to hold; the achieved one is shown above",
            )
            self.T = gui.add_dropdown(
                "Sampling time T",
                tuple(SAMPLING_TIMES),
                initial_value="10 ms",
                hint="the controller's sampling time; changing it restarts the run at t = 0",
            )
            self.save = gui.add_button(
                "Save run",
                icon=viser.Icon.DEVICE_FLOPPY,
                hint="store the run so far (trace.csv and figures under /api/runs/{id}); a run is "
                "also stored by itself when it finishes or fails, so none is lost",
            )
        # The world: friction first (what a lesson injects during a run), above the fold
        with gui.add_form("Friction") as self.friction_form:
            self.f_model = gui.add_dropdown(
                "Contact friction",
                FRICTION_MODELS,
                initial_value="none",
                hint="takes effect at the next sample. paper: eqs. (50)-(51); coulomb: "
                "mu |lambda|; lugre: ref. [8]; polished_rolling and unpolished_finger: the two "
                "set-ups of Fig. 3",
            )
            # Inject right under the choice (issue 17, item 1): choosing and injecting sit
            # together above the fold at 1366 x 768 (tests/browser/test_panel_fold_browser.py);
            # the numbers follow
            self.f_apply = gui.add_button(
                "Inject",
                icon=viser.Icon.BOLT,
                hint="apply the friction chosen here and the numbers below from the next sample "
                "(Enter in a box does too)",
            )
            self.friction_msg = gui.add_markdown("")
            self.f_mu = setting_number(gui, "mu", 0.47)
            self.f_b = setting_number(gui, "b", 0.61)
            self.f_cb = setting_number(gui, "cb", 0.47)
            self.j_visc = setting_number(gui, "joint_viscous", 0.0)
            self.j_coul = setting_number(gui, "joint_coulomb", 0.0)
            self.p_amp = setting_number(gui, "perturbation_amplitude", 0.0)
            self.p_freq = setting_number(gui, "perturbation_frequency", 1.0)

        with gui.add_folder("Surface"):
            self.surface = gui.add_dropdown(
                "Surface",
                m.SURFACE_CHOICES,
                initial_value="plane",
                hint="plane and plates switch at the next sample; to or from the sphere the run "
                "restarts on a path of that surface",
            )
            self.knows = gui.add_checkbox(
                "Controller knows curvature",
                False,
                hint="off: the controller is told the plate is flat (Experiment 5)",
            )
            self.surface_msg = gui.add_markdown("")

        with gui.add_form("Sensors") as self.sensor_form:
            self.sensor_box = {name: setting_number(gui, name, 0.0) for name in SENSOR_SETTINGS}
            self.sensor_apply = gui.add_button(
                "Apply", hint="the sensors as set above (Enter in a box does too)"
            )
            self.sensor_msg = gui.add_markdown("")

        with gui.add_form("Baseline (model_based)") as self.baseline_form:
            first = PRESETS["exp1"]
            self.baseline_box = {
                name: (setting_choice if SETTINGS[name].kind == "choice" else setting_number)(
                    gui, name, SETTINGS[name].get(first)
                )
                for name in BASELINE_SETTINGS
            }
            self.baseline_apply = gui.add_button(
                "Apply",
                hint="the computed-torque baseline's gains and model as set above "
                "(they act with the controller model_based only)",
            )
            self.baseline_msg = gui.add_markdown("")

        with gui.add_folder("Plant"):
            start = PRESETS["exp1"]
            self.plant_choice = {
                name: setting_choice(gui, name, SETTINGS[name].get(start)) for name in PLANT_CHOICES
            }
            with gui.add_form("Start off the path") as self.start_form:
                self.start_box = {name: setting_number(gui, name, 0.0) for name in START_SETTINGS}
                self.start_apply = gui.add_button(
                    "Apply", hint="start the run again at t = 0 with these initial errors"
                )
                self.start_msg = gui.add_markdown("")

        self.gain_slider: dict[str, viser.GuiSliderHandle[float]] = {}
        self.gain_text: dict[str, viser.GuiTextHandle] = {}
        self.gain_msg: dict[str, viser.GuiMarkdownHandle] = {}
        self._gain_group: dict[str, str] = {}
        with gui.add_folder("Gains", expand_by_default=False):
            gui.add_markdown(
                "Sliders move log10 of a gain, live. The box below each shows its value: type "
                "one and press Enter. A number sets all six entries of a diagonal gain."
            )
            self.gain_forms: dict[str, viser.GuiFormHandle] = {}
            for group, names in GAIN_GROUPS.items():
                with gui.add_form(group) as self.gain_forms[group]:
                    for name in names:
                        lo, hi = GAIN_LOG10_RANGE[name]
                        sym = GAIN_SYMBOLS.get(name, name)  # the paper's notation: ξ₁, K_γ
                        self.gain_slider[name] = gui.add_slider(
                            f"log₁₀ {sym}",
                            lo,
                            hi,
                            LOG10_STEP,
                            (lo + hi) / 2,
                            hint=f"{GAIN_EQUATIONS[name]}; the slider is over log10({name})",
                        )
                        self.gain_text[name] = gui.add_text(
                            sym,
                            "",
                            hint=f"{GAIN_EQUATIONS[name]} ('{name}' in --set and "
                            "lessons); type a value, press Enter",
                        )
                        self._gain_group[name] = group
                    self.gain_msg[group] = gui.add_markdown("")

        with gui.add_folder("View: camera and overlays"):
            self.cam_overview = gui.add_button("Overview", icon=viser.Icon.CAMERA)
            self.cam_close = gui.add_button(
                "Contact close-up",
                icon=viser.Icon.ZOOM_IN,
                hint="the contact, its arrows and labels, from about half a metre",
            )
            self.follow = gui.add_checkbox(
                "Close-up follows the tool",
                True,
                hint="Play frames the contact, and the camera moves with the tool (turn and "
                "zoom as you like: it keeps your view and moves it along)",
            )
            self.ov_contact = gui.add_checkbox(
                "Contact force parts",
                False,
                hint="the tangential part of the contact force = the friction force f_f (orange "
                "arrow, at the force arrows' scale); for Coulomb and LuGre the friction cone "
                "(half-angle atan mu, apex at the contact, opening into the surface) and the "
                "trail coloured blue where the contact sticks (|f_t| < mu λ), magenta where it "
                "slips",
            )
            self.ov_orient = gui.add_checkbox(
                "Orientation error",
                False,
                hint="the unit quaternion (eta, eps) of dR = R_d^T R_n as the controller takes "
                "it: an axis-angle arrow beside the tool; its label says how many mrad 1 cm is",
            )
            self.projector = gui.add_checkbox(
                "Projector mode",
                False,
                hint="large type, thick plot lines, arrows and labels: legible at the back of a "
                "room (this page only)",
            )
            self.fast_graphics = gui.add_checkbox(
                "Fast graphics",
                False,
                hint="no shadows and no sky light: the scene redraws about three times as fast "
                "on a computer without a graphics card (this page only)",
            )
            self.orient_md = gui.add_markdown("")
            self.projector_css = gui.add_html("")  # the page's type in projector mode
        # The plots: their own panel, docked left of the scene (app/ui/plots.py); the Sliding
        # mode group (app/ui/sliding_plots.py) is one of its tabs.
        self.plots = PlotsPanel(client)
        self.plots.on_mode = self._replot
        with self.plots.tab("Sliding mode"):
            self.sliding = SlidingPlots(gui)  # s, s_d, s1, sigma and the phase portrait
        # What the controls show of the server's settings: a control is only rewritten when
        # the server's value differs from what it last showed (never while a student types).
        self._shown_gain: dict[str, float | tuple[float, ...]] = {}
        self._shown_world: dict[str, object] = {}
        self._posted: dict[str, object] = {}
        self._plotted = False
        self._plot_time = -math.inf  # when the live plots were last drawn (time.monotonic)
        #: Live plots' redraws per second at most (a lecture's viewers share a budget of them).
        self.plot_hz = PLOT_HZ
        self.events_md = gui.add_markdown("")
        self.controls: list[Any] = [
            self.preset, self.gain_set, self.controller, self.play, self.pause, self.step,
            self.reset, self.speed, self.T, self.save, self.surface, self.knows, self.f_model,
            self.f_mu, self.f_b, self.f_cb, self.j_visc, self.j_coul, self.p_amp, self.p_freq,
            self.f_apply, *self.gain_slider.values(), *self.gain_text.values(),
            *self.sensor_box.values(), self.sensor_apply, *self.plant_choice.values(),
            *self.start_box.values(), self.start_apply,
            *self.baseline_box.values(), self.baseline_apply,
        ]  # fmt: skip
        self._connect()
        self.scene.set_follow(bool(self.follow.value))
        self.refresh_gate()

    # --- callbacks (viser's thread pool): validate, then post --------------------------------
    def _on(self, handle: Any, action: Callable[[], None], control: bool = True) -> None:
        # async: viser awaits it on its event loop, in the order the messages came, so two
        # actions never interleave (a slider's update and the Enter that sent it, ...). The
        # actions are short: validate, post, set a few handles. `control`: it acts on the loop
        # (refused for a lecture's viewers, whatever their page sends).
        async def callback(event: viser.GuiEvent) -> None:
            if event.client is None:  # set by the server itself (show): not a request
                return
            log.debug("gui %s = %r", getattr(handle, "label", "?"), getattr(handle, "value", None))
            if control and self.refused():
                return
            action()

        bind(handle, callback)

    def _connect(self) -> None:
        post = self.inbox.post
        self._on(self.play, self._play)
        self._on(self.pause, lambda: post(m.Pause()))
        self._on(self.step, lambda: post(m.Step(1)))
        self._on(self.reset, lambda: post(m.Reset()))
        self._on(self.save, lambda: post(m.SaveRun()))
        self._on(self.preset, lambda: post(m.LoadPreset(self.preset.value)))
        self._on(self.controller, lambda: self._change({"controller": self.controller.value}))
        self._on(self.gain_set, lambda: self._change({"gains": self.gain_set.value}))
        self._on(self.speed, self._speed_changed)
        self._on(self.T, self._sampling_time_changed)
        self._on(self.cam_overview, self.scene.camera_overview, control=False)
        self._on(self.cam_close, self.scene.camera_close_up, control=False)
        self._on(self.ov_contact, self._overlays_changed, control=False)
        self._on(self.follow, lambda: self.scene.set_follow(bool(self.follow.value)), control=False)
        self._on(self.projector, self._projector_changed, control=False)
        self._on(
            self.fast_graphics,
            lambda: self.scene.set_fast_graphics(bool(self.fast_graphics.value)),
            control=False,
        )
        self._on(self.ov_orient, self._overlays_changed, control=False)
        if self.token is not None:

            async def token_given(event: viser.GuiEvent) -> None:  # never logs the value
                if event.client is not None:
                    self._token_entered()

            self.token_submit.on_click(token_given)
        self._on(self.surface, self._surface_changed)
        self._on(self.knows, self._surface_changed)
        self._on(self.f_model, self._friction_model_changed)
        self._on(self.f_apply, self._friction_submitted)
        self._on_submit(self.friction_form, self._friction_submitted)
        self._on(self.sensor_apply, self._sensors_submitted)
        for name, box in self.plant_choice.items():
            self._on(box, lambda n=name, b=box: self._change({n: b.value}))  # type: ignore[misc]
        self._on_submit(self.sensor_form, self._sensors_submitted)
        self._on(self.start_apply, self._start_submitted)
        self._on_submit(self.start_form, self._start_submitted)
        self._on(self.baseline_apply, self._baseline_submitted)
        self._on_submit(self.baseline_form, self._baseline_submitted)
        for name in self.gain_slider:
            self._on(self.gain_slider[name], lambda n=name: self._gain_slider_moved(n))  # type: ignore[misc]
        for group, form in self.gain_forms.items():
            self._on_submit(form, lambda g=group: self._gains_submitted(g))  # type: ignore[misc]

    def _on_submit(self, form: viser.GuiFormHandle, action: Callable[[], None]) -> None:
        async def callback(event: viser.GuiEvent) -> None:  # in order, as in _on
            if event.client is not None:
                log.debug("gui submit %s", form.label)
                if not self.refused():
                    action()

        form.on_submit(callback)

    def _play(self) -> None:
        self.inbox.post(m.Play())
        self.scene.frame_contact()  # the close-up, if it follows the tool

    def set_look(self, look: PageLook) -> None:
        """Projector mode and the graphics of this page, as its View checkboxes set them."""
        if look.graphics not in GRAPHICS:
            raise ValueError(f"graphics must be one of {', '.join(GRAPHICS)}: {look.graphics!r}")
        set_value(self.projector, look.projector)
        self._projector_changed()
        set_value(self.fast_graphics, look.graphics == "fast")
        self.scene.set_fast_graphics(look.graphics == "fast")

    def _projector_changed(self) -> None:
        """Projector mode on or off, for this page: type, plot lines, the scene's arrows."""
        on = bool(self.projector.value)
        self.projector_css.content = PROJECTOR_CSS if on else ""
        self.client.gui.main_panel.set_width(PROJECTOR_CONTROL_WIDTH if on else CONTROL_WIDTH)
        self.scene.set_projector(on)
        self.plots.set_factor(PROJECTOR_WIDTH if on else 1.0)
        self._replot()

    def _speed_changed(self) -> None:
        try:
            self.inbox.set_speed(pick(SPEEDS, self.speed.value, "speed"))
        except ValueError as exc:
            self._set(self.note, f"⚠ {md_text(exc)}; the speed is kept")

    def _change(self, change: dict[str, Any]) -> None:
        """Post one ChangeSettings (an unknown name is refused here, a bad value by the worker)."""
        try:
            self.inbox.change(change)
        except PresetError as exc:
            self._set(self.note, f"⚠ {md_text(exc)}")

    def _sampling_time_changed(self) -> None:
        try:
            self._change({"T": pick(SAMPLING_TIMES, self.T.value, "T")})
        except ValueError as exc:
            self._set(self.note, f"⚠ {md_text(exc)}; T is kept")

    def _overlays_changed(self) -> None:
        self.scene.set_overlays(
            contact=bool(self.ov_contact.value), orientation=bool(self.ov_orient.value)
        )
        if self.on_redraw is not None:  # draw them now, even if nothing moves
            self.on_redraw()

    # --- lecture mode ---------------------------------------------------------------------------
    def may_control(self) -> bool:
        return self.gate is None or self.gate() is None

    def refused(self) -> bool:
        """True (and say why, and show the settings in force again) if this client may not
        control the loop now."""
        reason = None if self.gate is None else self.gate()
        if reason is None:
            return False
        log.info("client %s: a loop control refused (lecture mode)", self.client.client_id)
        self.lecture_md.content = f"{LECTURE_REFUSAL}  \n({md_text(reason)})"
        if self.snap is not None:  # put back what a refused control may show
            self._shown_gain.clear()
            self._shown_world.clear()
            self._show_settings(self.snap)
        return True

    def refresh_gate(self) -> None:
        """Enable or disable the loop controls as the gate says (lecture mode)."""
        disabled = not self.may_control()
        for handle in self.controls:
            if handle.disabled != disabled:
                handle.disabled = disabled

    def _token_entered(self) -> None:
        assert self.token is not None and self.check_token is not None
        typed = self.token.value
        if not typed:
            return
        set_value(self.token, "")  # the token does not stay in the page
        try:
            right = self.check_token(typed)
        except RuntimeError as exc:  # too many wrong tokens (app.lab.session.TokenThrottled)
            self.lecture_md.content = f"⚠ {md_text(exc)}"
            return
        if right:
            if self.on_teacher is not None:
                self.on_teacher()
            self.lecture_md.content = (
                "**Lecture mode**: you are the teacher; the controls are yours."
            )
            self.teacher_folder.visible = False  # nothing left to do in it
            self.refresh_gate()
        else:
            self.lecture_md.content = "⚠ that is not the teacher token"

    def _preset(self) -> Preset:
        return self.snap.preset if self.snap is not None else PRESETS[self.preset.value]

    def _surface_changed(self) -> None:
        knows = "true" if self.knows.value else "flat"
        self._change({"surface": self.surface.value, "surface_model": knows})

    def _gain_slider_moved(self, name: str) -> None:
        try:
            value = gain_from_slider(name, self.gain_slider[name].value)
        except ValueError as exc:  # GainError too
            self._refuse_gain(name, str(exc))
            return
        self._post_gain(name, value, from_slider=True)

    def _gains_submitted(self, group: str) -> None:
        """Enter in a gain box: post every gain of the group whose box was changed."""
        for name in GAIN_GROUPS[group]:
            text = self.gain_text[name].value
            try:
                value = gain_from_text(name, text)
            except ValueError as exc:  # GainError too: the message names the equation
                self._refuse_gain(name, str(exc))
                continue
            if value != self._shown_gain.get(name):
                self._post_gain(name, value, from_slider=False)

    def _post_gain(self, name: str, value: float | tuple[float, ...], from_slider: bool) -> None:
        try:
            check_gain(name, value)  # sim's rule for this gain
        except GainError as exc:
            self._refuse_gain(name, str(exc))
            return
        self.gain_msg[self._gain_group[name]].content = ""
        self._shown_gain[name] = value  # first: a concurrent Enter must not post it again
        if from_slider:
            set_value(self.gain_text[name], fmt_gain(value))
        else:
            self._set_slider(name, value)
        self.inbox.set_gain(name, value)

    def _refuse_gain(self, name: str, reason: str) -> None:
        """Say why next to the control and put the value in force back."""
        self.gain_msg[self._gain_group[name]].content = f"⚠ {md_text(reason)}; kept {name} = " + (
            fmt_gain(getattr(self.snap.gains, name)) if self.snap else "as it was"
        )
        if self.snap is not None:
            current = getattr(self.snap.gains, name)
            set_value(self.gain_text[name], fmt_gain(current))
            self._set_slider(name, current)
            self._shown_gain[name] = _gain_value(current)

    def _set_slider(self, name: str, value: object) -> None:
        v = _first(value)
        if v > 0.0:
            lo, hi = GAIN_LOG10_RANGE[name]
            set_value(self.gain_slider[name], round(min(hi, max(lo, math.log10(v))), 2))

    def _friction_model_changed(self) -> None:
        """A new contact friction model, with its own parameters, at the next sample."""
        try:
            friction = with_overrides(self._preset(), {"friction": self.f_model.value}).friction
        except (PresetError, ValueError) as exc:
            self.friction_msg.content = f"⚠ {md_text(exc)}; the friction in force is kept"
            self._show_friction(self._preset().friction)
            return
        self.friction_msg.content = ""
        self._show_friction(friction)
        self._post_settings({"friction": self.f_model.value})

    def _friction_submitted(self) -> None:
        """Inject (or Enter): post what changed of contact friction, joint friction, tau_p."""
        preset = self._preset()
        try:
            settings = friction_overrides(
                self.f_model.value, self.f_mu.value, self.f_b.value, self.f_cb.value,
                self.j_visc.value, self.j_coul.value, self.p_amp.value, self.p_freq.value,
            )  # fmt: skip
            check_world(preset, settings)
        except (PresetError, ValueError) as exc:
            self.friction_msg.content = f"⚠ {md_text(exc)}; the friction in force is kept"
            self._show_friction(preset.friction)
            self._show_joint(preset)
            return
        self.friction_msg.content = ""
        self._post_settings(settings)

    def _sensors_submitted(self) -> None:
        """Apply (or Enter) in the Sensors form: what changed of the sensors, one change."""
        asked = {name: box.value for name, box in self.sensor_box.items()}
        try:
            with_overrides(self._preset(), asked)
        except (PresetError, ValueError) as exc:
            self.sensor_msg.content = f"⚠ {md_text(exc)}; the sensors in force are kept"
            self._show_sensors(self._preset())
            return
        self.sensor_msg.content = ""
        self._post_settings(asked)

    def _start_submitted(self) -> None:
        """Apply (or Enter) in the Start off the path form: the initial errors, one change (a
        restart at t = 0)."""
        asked = {name: box.value for name, box in self.start_box.items()}
        try:
            with_overrides(self._preset(), asked)
        except (PresetError, ValueError) as exc:
            self.start_msg.content = f"⚠ {md_text(exc)}; the start in force is kept"
            for name, box in self.start_box.items():
                set_value(box, SETTINGS[name].get(self._preset()))
            return
        self.start_msg.content = ""
        self._post_settings(asked)

    def _baseline_submitted(self) -> None:
        """Apply (or Enter) in the Baseline form: what changed of the baseline, one change."""
        asked = {name: box.value for name, box in self.baseline_box.items()}
        try:
            with_overrides(self._preset(), asked)
        except (PresetError, ValueError) as exc:
            self.baseline_msg.content = f"⚠ {md_text(exc)}; the baseline in force is kept"
            self._show_baseline(self._preset())
            return
        self.baseline_msg.content = ""
        self._post_settings(asked)

    def _post_settings(self, asked: dict[str, Any]) -> None:
        """Post what of `asked` differs from the settings in force and from what was just
        posted (a double Enter posts once)."""
        preset = self._preset()
        try:
            change = settings_change(preset, asked)
        except (PresetError, ValueError) as exc:  # checked by the caller; a race: say it
            self.friction_msg.content = f"⚠ {md_text(exc)}"
            return
        change = {k: v for k, v in change.items() if self._posted.get(k, object()) != v}
        if not change:
            log.debug("not posted (in force already): %r", asked)
            return
        self._posted.update(change)
        if any(SETTINGS[k].group == "friction" for k in change if k in SETTINGS):
            # the Friction form is shown again from the next snapshot; another form's change
            # (the sensors) leaves it alone, so an edit in progress there is not overwritten
            self._shown_world.update(friction=None, joint_friction=None, perturbation=None)
        self._change(change)

    # --- showing what the server has (publisher thread) --------------------------------------
    def _show_friction(self, f: ContactFriction) -> None:
        self._shown_world["friction"] = f
        params = friction_params(f)
        if f.name in FRICTION_MODELS:
            set_value(self.f_model, f.name)
        for handle, key in ((self.f_mu, "mu"), (self.f_b, "b"), (self.f_cb, "cb")):
            value = params[key]
            handle.disabled = value is None
            hint = SETTINGS[key].hint  # derived now: what applies to the model in force
            handle.hint = hint if value is not None else f"{hint} (not of the {f.name} model)"
            if value is not None:
                set_value(handle, round(value, 6))

    def _show_sensors(self, p: Preset) -> None:
        for name, box in self.sensor_box.items():
            set_value(box, SETTINGS[name].get(p))

    def _show_baseline(self, p: Preset) -> None:
        for name, box in self.baseline_box.items():
            set_value(box, SETTINGS[name].get(p))

    def _show_joint(self, p: Preset) -> None:
        self._shown_world["joint_friction"] = p.joint_friction
        self._shown_world["perturbation"] = p.perturbation
        set_value(self.j_visc, float(p.joint_friction.viscous[0]))
        set_value(self.j_coul, float(p.joint_friction.coulomb[0]))
        set_value(self.p_amp, float(p.perturbation.amplitude[0]))
        set_value(self.p_freq, float(p.perturbation.frequency))

    def _controller_options(self, current: str = "") -> None:
        """The Controller list: the built-in ones, then the files of serve --controllers DIR as
        they are now (read again when a file changed), and the run's own if it is gone."""
        names: tuple[str, ...] = CONTROLLER_NAMES
        if self.controllers is not None:
            names = (*names, *self.controllers.current().names)
        if current and current not in names:
            names = (*names, current)
        if tuple(self.controller.options) != names:
            self.controller.options = names

    def _show_settings(self, snap: Snapshot) -> None:
        p = snap.preset
        set_value(self.preset, snap.base_preset)
        self.title.content = (
            f"*{PRESETS[snap.base_preset].title}* ({PRESETS[snap.base_preset].section})"
        )
        self._controller_options(snap.controller)
        set_value(self.controller, snap.controller)
        set_value(self.gain_set, p.gain_set)
        label = _t_label(p.T)
        if label not in self.T.options:
            self.T.options = (*self.T.options, label)
        set_value(self.T, label)
        set_value(self.surface, surface_choice(p.surface))
        if "plate" in surface_choice(p.surface):  # what the controller is told of the curvature
            set_value(self.knows, SETTINGS["surface_model"].get(p) == "true")
        self._posted.clear()  # what was posted is in force now (or was refused)
        if p.friction != self._shown_world.get("friction"):
            self._show_friction(p.friction)
        if (p.joint_friction, p.perturbation) != (
            self._shown_world.get("joint_friction"),
            self._shown_world.get("perturbation"),
        ):
            self._show_joint(p)
        self._show_sensors(p)
        self._show_baseline(p)
        for name, box in self.plant_choice.items():
            set_value(box, SETTINGS[name].get(p))
        for name, box in self.start_box.items():
            set_value(box, SETTINGS[name].get(p))
        # notes about an earlier refusal speak of settings no longer in force: not kept
        for md in (self.friction_msg, self.surface_msg, self.sensor_msg, self.start_msg):
            if md.content.startswith("⚠"):
                md.content = ""
        for name in self.gain_slider:
            value = _gain_value(getattr(snap.gains, name))
            if value != self._shown_gain.get(name):  # changed on the server: show it
                set_value(self.gain_text[name], fmt_gain(value))
                self._set_slider(name, value)
                self._shown_gain[name] = value

    def show(self, snap: Snapshot) -> None:
        if self.controllers is not None:  # a file of the folder may have changed
            self._controller_options(snap.controller)
        """Status, settings (when they changed) and the live traces (unless replaying)."""
        if snap.settings_version != self._settings_version:
            self._settings_version = snap.settings_version
            self._show_settings(snap)
        if self.schedule is not None:
            self._show_schedule(snap)
        # set once its settings are shown: who waits on `snap` finds the boxes as it says
        self.snap = snap
        speed = "as fast as possible" if snap.speed is None else f"{snap.speed:g}x"
        rate = "–" if snap.rate is None else f"{snap.rate:.3f}"
        p = snap.preset
        self._set(
            self.status,
            (
                f"**{snap.base_preset}** · {snap.controller} · {surface_choice(p.surface)}"
                f" · {p.plant} plant · **{snap.status}**  \n"
                f"t = **{snap.t:.3f} s** of {p.duration:g} s · T = {p.T * 1e3:g} ms"
                f"  \nreal-time factor **{rate}** (asked {speed})"
            ),
        )
        note = md_body(snap.message)
        if snap.failure:
            note = f"⚠ **{md_body(snap.failure)}**" + (f"  \n{note}" if note else "")
            if snap.failure_detail:  # a controller of one's own: its traceback, escaped
                note += "\n\n" + md_lines(snap.failure_detail)
        if snap.saved_run:
            run = snap.saved_run
            note += (
                f"  \nSaved run: [status](/api/runs/{run}) · [trace.csv](/api/runs/{run}/trace.csv)"
                f" · [bundle.zip](/api/runs/{run}/bundle.zip)"
                f" · [force figure](/api/runs/{run}/figures/force.png)"
            )
            if run != self._saved_seen:
                self._saved_seen = run
                if self.on_saved is not None:  # the Replay list shows it without a Refresh
                    self.on_saved()
        self._set(self.note, note)
        if not self.replaying:
            self.show_orientation(self.scene.last_orientation)
            self._show_plots(snap)
        if snap.recent_events != self._events_text[0]:  # the same events: the same text
            self._events_text = (snap.recent_events, events_markdown(snap.recent_events))
        self._set(self.events_md, self._events_text[1])

    def refresh_schedule(self) -> None:
        """The schedule's lines again if the teacher's file changed (a paused run publishes
        no snapshot: the publisher calls this while it waits)."""
        if self.schedule is not None and self.snap is not None:
            self._show_schedule(self.snap)

    def _show_schedule(self, snap: Snapshot) -> None:
        """The teacher's schedule: its events, whether this run has them, a broken edit."""
        assert self.schedule is not None
        state = self.schedule.current()
        key = (snap.settings_version, state.version, snap.schedule_origin)
        if key == self._schedule_shown:
            return
        self._schedule_shown = key
        self._set(self.schedule_md, schedule_markdown(state, snap.preset.schedule,
                                                      snap.schedule_origin))  # fmt: skip

    def show_orientation(self, err: OrientationError | None) -> None:
        """Sign in use, angle and norm drift of the orientation quaternion (overlay on)."""
        if err is None or not self.ov_orient.value:
            self._set(self.orient_md, "")
            return
        if err.negative:
            sign = (
                "**η < 0** (quaternion hemisphere free: the controller takes −q, the same "
                "rotation, and eq. (44) turns the tool the long way round)"
            )
        else:
            sign = "η ≥ 0" + (
                " (the matrix gave η < 0: −q is used, the same rotation)" if err.flipped else ""
            )
        self._set(
            self.orient_md,
            f"dR = R_dᵀR_n: η = {err.eta:.6f}, ε = ({', '.join(f'{x:.2e}' for x in err.eps)})  \n"
            f"angle **{err.angle * 1e3:.3f} mrad** · sign in use: {sign}  \n"
            f"|q| − 1 = {err.norm_drift:.1e}: q is computed from a rotation matrix at every "
            "sample (not integrated), so its norm drifts by rounding only",
        )

    def _show_plots(self, snap: Snapshot, force: bool = False) -> None:
        self.sliding.show(snap.sliding)
        w = snap.window
        now = time.monotonic()
        if snap.status == "playing" and not force and now - self._plot_time < 1.0 / self.plot_hz:
            return  # the scene moves at the display rate; the plots need fewer redraws
        self._plot_time = now
        if len(w.t) >= 2:
            self.plots.show(w.t, w.series, w.events, frame_memo(w))
        elif self._plotted:  # a new run: back to the placeholder (uPlot needs two points)
            self.plots.clear()
        self._plotted = len(w.t) >= 2

    def _replot(self) -> None:
        """The Axes choice changed: draw the live plots again (unless a replay shows)."""
        if self.snap is not None and not self.replaying:
            self._show_plots(self.snap, force=True)
        elif self.on_replot is not None:
            self.on_replot()

    @staticmethod
    def _set(handle: viser.GuiMarkdownHandle, content: str) -> None:
        set_markdown(handle, content)  # only what changed (app.ui.send)


def events_markdown(events: Sequence[Event]) -> str:
    """The panel's list of the run's recent events (every text escaped)."""
    text = "  \n".join(
        f"t = {e.t:.3f} s · {md_text(e.kind, 40)} "
        + ", ".join(f"{md_text(k, 40)}={md_text(_short(v), 80)}" for k, v in e.detail.items())
        for e in events
    )
    return f"**Events of this run**  \n{text}" if text else ""


def schedule_markdown(state: ScheduleState, in_run: tuple[Scheduled, ...], origin: str) -> str:
    """The panel's lines on the teacher's schedule (every text from the file escaped)."""
    events = " · ".join(
        f"t = {e.t:g} s: " + ", ".join(f"{md_text(k, 40)} = {md_text(_short(v), 40)}"
                                        for k, v in e.change)
        for e in state.schedule
    ) or "no events"  # fmt: skip
    out = f"**The teacher's schedule** ({md_text(state.file, 80)}), for every student: {events}"
    if origin != "teacher":
        out += f"  \n*This run's schedule: {md_text(origin, 300)}*"
        if in_run:
            out += ": " + md_text(schedule_text(in_run), 300)
    elif in_run != state.schedule:
        out += "  \n*The file has changed: this run keeps the events it started with; Reset "
        out += "takes the new ones*"
    if state.problem:
        out += f"  \n⚠ the file's last edit is not used: {md_text(state.problem, 400)}; the "
        out += "events above stay in force"
    return out


def _short(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, tuple):
        return fmt_gain(v)
    return str(v)


#: The Replay & compare folder's place: after every other folder of the control panel.
REPLAY_ORDER = 1e12
NO_RUNS = "(no stored run yet)"
MAX_FILTER = 80  # characters of the runs' filter that count
NO_COMPARE = "(none)"


class ReplayPanel:
    """Replay & compare: a stored run on a time slider, another overlaid; this client's own.

    The replay has its own clock and thread (app.runs.replay.ReplayPlayer); GUI callbacks only set
    the clock or load runs, and the player draws. While a run is replayed, the publisher leaves
    the scene and the live plots alone (`live_panel.replaying`), and the player feeds the Sliding
    mode tab the replayed run's samples (`_show_sliding`); Back to live gives them back (the
    latest live snapshot drawn again: `redraw_live`).
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        store: RunSource | None,
        scene: LabScene,
        live_panel: LabPanel,
        display_lock: threading.Lock,
        redraw_live: Callable[[], None],
        may_change: Callable[[Any], str | None] | None = None,
        check_token: Callable[[str], bool] | None = None,
        on_teacher: Callable[[], None] | None = None,
    ) -> None:
        self.client = client
        self.store = store
        #: None if this client may rename / delete a stored run, else why not (ownership:
        #: app.lab.session.Session.may_change); None here: everyone may (a test's panel).
        self.may_change = may_change or (lambda rec: None)
        self.scene = scene
        self.live_panel = live_panel
        self.lock = display_lock
        self.redraw_live = redraw_live
        self.comparison: Comparison | None = None
        self.clock: ReplayClock | None = None
        self.player: ReplayPlayer | None = None
        self.plots: list[viser.GuiUplotHandle] = []
        self._ranges: list[tuple[float, float]] = []
        self.runs: dict[str, str] = {}  # label -> run id
        self._world_version = 0
        self._world: World | None = None
        self.shown_t: float | None = None  # replay time last drawn (scene and plots)
        self.shown_cursor: int | None = None
        self._cache: dict[str, StoredRun] = {}
        self._armed_delete = ""  # the run a first press of Delete asked about
        gui = client.gui
        # last in the panel, after the Lesson folder (which is made after this one)
        with gui.add_folder(
            "Replay & compare", expand_by_default=False, order=REPLAY_ORDER
        ) as self.folder:
            gui.add_markdown(
                "Every run is stored: when you press **Save run**, and by itself when it "
                "finishes or fails. Replay one here (your own view: the live run goes on)."
            )
            self.filter = gui.add_text(
                "Filter runs",
                "",
                hint="list only the runs whose name contains this text (a preset, a friction "
                "model, a word of a name), case ignored",
            )
            self.run = gui.add_dropdown("Stored run", (NO_RUNS,), hint="newest first")
            self.refresh = gui.add_button("Refresh list", icon=viser.Icon.REFRESH)
            self.name = gui.add_text(
                "Name", "", hint="a name for the chosen run (1 to 80 characters); press Rename"
            )
            self.rename = gui.add_button("Rename", icon=viser.Icon.PENCIL)
            self.delete = gui.add_button(
                "Delete",
                icon=viser.Icon.TRASH,
                hint="remove the chosen run and its files (press twice: the second confirms)",
            )
            self.runs_msg = gui.add_markdown("")
            self.load = gui.add_button(
                "Load", icon=viser.Icon.PLAYER_PLAY, hint="show this run: time slider, plots"
            )
            self.compare = gui.add_dropdown(
                "Compare with",
                (NO_COMPARE,),
                hint="a second run overlaid in every plot (dashed, at the first run's times) "
                "and as a translucent ghost arm in the scene",
            )
            self.difference = gui.add_checkbox(
                "Difference a − b", False, hint="plot the replayed run minus the compared one"
            )
            self.time = gui.add_slider("Replay time [s]", 0.0, 1.0, 0.01, 0.0, disabled=True)
            self.r_play = gui.add_button("Play replay", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.r_pause = gui.add_button(
                "Pause replay", icon=viser.Icon.PLAYER_PAUSE, disabled=True
            )
            self.r_speed = gui.add_dropdown(
                "Replay speed", tuple(REPLAY_SPEEDS), initial_value="1x", disabled=True
            )
            self.info = gui.add_markdown("")
            self.back = gui.add_button("Back to live", icon=viser.Icon.ARROW_BACK, disabled=True)
            self.check_token = check_token
            self.on_teacher = on_teacher
            self.token: viser.GuiTextHandle | None = None
            if check_token is not None:
                self.token = gui.add_text(
                    "Teacher token",
                    "",
                    hint="the teacher's token (forcelab serve --teacher-token): this page may "
                    "then rename and delete every stored run",
                )
                self.token_submit = gui.add_button("I am the teacher", icon=viser.Icon.KEY)
        self.traces = live_panel.plots.replay_box  # the replay's plots: first in the plots tab
        live_panel.on_replot = self.redraw_plots
        self._connect()
        self.refresh_list()

    # --- callbacks ----------------------------------------------------------------------------
    def _on(self, handle: Any, action: Callable[[], object]) -> None:
        # Not async: loading a run reads its file and builds plots, which must not hold up
        # viser's event loop; viser runs these in its thread pool (open and draw take the lock).
        def callback(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            log.debug("replay gui %s", getattr(handle, "label", "?"))
            action()

        bind(handle, callback)

    def _connect(self) -> None:
        self._on(self.refresh, self.refresh_list)
        self._on(self.filter, self.refresh_list)
        self._on(self.run, self._chosen)
        self._on(self.rename, self._rename)
        self._on(self.delete, self._delete)
        self._on(self.load, lambda: self.open(self.runs.get(self.run.value, "")))
        self._on(self.compare, self._compare_changed)
        self._on(self.difference, self._compare_changed)
        self._on(self.time, lambda: self.seek(float(self.time.value)))
        self._on(self.r_play, self.play)
        self._on(self.r_pause, self.pause)
        self._on(self.r_speed, self._speed_changed)
        self._on(self.back, self.leave)
        if self.token is not None:
            self._on(self.token_submit, self._token_entered)

    def _token_entered(self) -> None:
        assert self.token is not None and self.check_token is not None
        typed = str(self.token.value)
        if not typed:
            return
        set_value(self.token, "")  # the token does not stay in the page
        try:
            right = self.check_token(typed)
        except RuntimeError as exc:  # too many wrong tokens (app.lab.session.TokenThrottled)
            self.runs_msg.content = f"⚠ {md_text(exc)}"
            return
        if not right:
            self.runs_msg.content = "⚠ that is not the teacher token"
            return
        if self.on_teacher is not None:
            self.on_teacher()
        self.runs_msg.content = "You are the teacher: you may rename and delete every run."
        self.token.visible = False
        self.token_submit.visible = False

    def refresh_list(self) -> None:
        """The stored runs, newest first (finished ones; a run still saving shows as such)."""
        wanted = str(self.filter.value).strip().lower()[:MAX_FILTER]
        records = self.store.list(limit=200 if wanted else 50) if self.store is not None else []
        # Options are text to viser (React renders them, no HTML): the name as it is
        # (tests/browser/test_plant_browser.py shows it inert).
        listed = ((list_label(r), r.id) for r in records)  # summaries: cached by the store
        self.runs = dict(itertools.islice(((k, v) for k, v in listed if wanted in k.lower()), 50))
        labels = tuple(self.runs) or ("(no stored run matches the filter)" if wanted else NO_RUNS,)
        current = self.run.value
        self.run.options = labels
        set_value(self.run, current if current in self.runs else labels[0])
        ccur = self.compare.value
        self.compare.options = (NO_COMPARE, *self.runs)
        set_value(self.compare, ccur if ccur in self.runs else NO_COMPARE)

    # --- naming and deleting stored runs -------------------------------------------------------
    def _chosen(self) -> None:
        self._armed_delete = ""
        self.runs_msg.content = ""
        chosen = self.runs.get(self.run.value)
        rec = self.store.get(chosen) if self.store is not None and chosen else None
        set_value(self.name, rec.name if rec is not None else "")

    def _rename(self) -> None:
        run_id = self.runs.get(self.run.value, "")
        if not run_id or self.store is None:
            self.runs_msg.content = "⚠ choose a stored run first"
            return
        if self._refused(run_id):
            return
        try:
            self.store.rename(run_id, str(self.name.value))
        except (KeyError, ValueError) as exc:  # StoreError is a ValueError: the rule broken
            self.runs_msg.content = f"⚠ {md_text(str(exc).strip(chr(39)))}; the name is kept"
            return
        self.runs_msg.content = f"run {run_id} is now named *{md_text(self.name.value.strip())}*"
        self.refresh_list()
        label = next((k for k, v in self.runs.items() if v == run_id), None)
        if label is not None:
            set_value(self.run, label)

    def _delete(self) -> None:
        run_id = self.runs.get(self.run.value, "")
        if not run_id or self.store is None:
            self.runs_msg.content = "⚠ choose a stored run first"
            return
        if self._refused(run_id):
            return
        if self._armed_delete != run_id:  # the first press asks
            self._armed_delete = run_id
            self.runs_msg.content = f"Press **Delete** again to remove run {run_id} for good."
            return
        self._armed_delete = ""
        if self.active and run_id in self._cache:
            self.runs_msg.content = "⚠ this run is being replayed: Back to live first"
            return
        try:
            self.store.delete(run_id)
        except (KeyError, ValueError, RuntimeError) as exc:
            self.runs_msg.content = f"⚠ {md_text(str(exc).strip(chr(39)))}"
            return
        self._cache.pop(run_id, None)
        self.runs_msg.content = f"run {run_id} is deleted"
        self.refresh_list()

    def _refused(self, run_id: str) -> bool:
        """True (and say why) if this client may not change the run."""
        rec = self.store.get(run_id) if self.store is not None else None
        if rec is None:
            self.runs_msg.content = f"⚠ no stored run {md_text(run_id)}"
            return True
        reason = self.may_change(rec)
        if reason is not None:
            self.runs_msg.content = f"⚠ {md_text(reason)}"
            return True
        return False

    def _stored(self, run_id: str) -> StoredRun:
        run = self._cache.get(run_id)
        if run is None:
            if self.store is None:
                raise ReplayError("this lab has no run store")
            run = load_run(self.store, run_id)
            self._cache[run_id] = run
        return run

    def _keep_cached(self, *run_ids: str) -> None:
        """Forget the runs no longer shown (a sec5 run holds 80 000 samples)."""
        self._cache = {k: v for k, v in self._cache.items() if k in run_ids}

    # --- replay -------------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        return self.comparison is not None

    def open_pair(self, run_a: str, run_b: str, wait: float = 60.0) -> bool:
        """Replay run_a with run_b overlaid, choosing both in the dropdowns (a lesson's
        comparison); waits up to `wait` seconds for runs still being written to the store."""
        deadline = time.monotonic() + wait
        while self.store is not None and time.monotonic() < deadline:
            recs = [self.store.get(r) for r in (run_a, run_b)]
            if any(r is None for r in recs) or all(r.status == "done" for r in recs):
                break
            time.sleep(0.25)
        self.refresh_list()
        labels = {v: k for k, v in self.runs.items()}
        if run_a in labels:
            set_value(self.run, labels[run_a])
        if run_b in labels:
            set_value(self.compare, labels[run_b])
        return self.open(run_a, run_b)

    def open(self, run_id: str, compare_id: str | None = None) -> bool:
        """Leave the live view and show run `run_id` (and `compare_id` overlaid); False (with
        the reason shown) if it cannot be replayed."""
        if not run_id:
            self.info.content = "⚠ no stored run to load: save one (or let one finish) first"
            return False
        try:
            a = self._stored(run_id)
            if compare_id is None:
                compare_id = self.runs.get(self.compare.value)
            b = self._stored(compare_id) if compare_id else None
        except ReplayError as exc:
            self.info.content = f"⚠ {md_text(exc)}"
            return False
        comparison = Comparison(a, b, difference=bool(self.difference.value) and b is not None)
        self._keep_cached(a.run_id, *(() if b is None else (b.run_id,)))
        with self.lock:
            t = 0.0 if self.clock is None or self.comparison is None else self.clock.t
            if self.comparison is None or self.comparison.a.run_id != run_id:
                t = 0.0
            self.comparison = comparison
            self.live_panel.replaying = True
            self.live_panel.plots.set_live_visible(False)
            self._world_version -= 1  # negative: never a live world's version
            self._world = a.world(self._world_version)
            self._make_plots(comparison, t)
        step = max(float(a.preset.T), a.duration / 2000.0)
        self.time.min, self.time.max, self.time.step = 0.0, max(a.duration, step), step
        for h in (self.time, self.r_play, self.r_pause, self.r_speed, self.back):
            h.disabled = False
        if self.clock is None:
            self.clock = ReplayClock(a.duration)
            self.clock.set_speed(REPLAY_SPEEDS[self.r_speed.value])
        self.clock.duration = a.duration
        self.clock.seek(t)
        self.shown_t = None
        if self.player is None:
            self.player = ReplayPlayer(
                self.clock, self.draw, name=f"forcelab-replay-{self.client.client_id}"
            )
            self.player.start()
        self.player.redraw()
        return True

    def _compare_changed(self) -> None:
        if self.comparison is not None:
            self.open(self.comparison.a.run_id)

    def _speed_changed(self) -> None:
        if self.clock is not None:
            self.clock.set_speed(REPLAY_SPEEDS[self.r_speed.value])

    def seek(self, t: float) -> None:
        if self.clock is not None and self.player is not None:
            self.clock.seek(t)
            self.player.wake()

    def play(self) -> None:
        if self.clock is not None and self.player is not None:
            self.clock.play()
            self.player.wake()

    def pause(self) -> None:
        if self.clock is not None and self.player is not None:
            self.clock.pause()
            self.player.wake()

    def leave(self) -> None:
        """Back to live: the replay stops; the publisher draws the live run again."""
        if self.clock is not None:
            self.clock.pause()
        with self.lock:
            self.comparison = None
            for plot in self.plots:
                plot.remove()
            self.plots = []
            self.live_panel.plots.set_live_visible(True)
            self.live_panel.replaying = False
            self.scene.show_ghost(None, None)
        for h in (self.time, self.r_play, self.r_pause, self.r_speed, self.back):
            h.disabled = True
        self.info.content = ""
        self.shown_t = None
        self.redraw_live()

    def redraw(self) -> bool:
        """Draw the replay again at its time (an overlay was switched); False if not replaying."""
        if self.comparison is None or self.player is None:
            return False
        self.player.redraw()
        return True

    def close(self) -> None:
        if self.player is not None:
            self.player.stop()

    # --- drawing (the player's thread) --------------------------------------------------------
    def _make_plots(self, comparison: Comparison, t: float) -> None:
        for plot in self.plots:
            plot.remove()
        self.plots = []
        self._ranges = []
        mode = self.live_panel.plots.mode
        f = self.live_panel.plots.factor  # projector mode: thicker lines
        with self.traces:
            for pd in comparison.plots(t):
                series: list[Any] = [T_SERIES]
                for label, kind, name in zip(pd.labels, pd.kinds, pd.names, strict=True):
                    # every quantity as sim.study.style draws it; run b dotted and lighter
                    series.append(series_style(name, label, compare=kind == "b", factor=f))
                series.extend(mark_series(f))
                series.append(
                    {
                        "label": "cursor",
                        "stroke": "rgba(0,0,0,0)",
                        "points": {
                            "show": True,
                            "size": 13,
                            "fill": "#ffd400",
                            "stroke": "#000000",
                            "width": 2,
                        },
                    }
                )
                # NaN marks gaps (b outside its span, all but the cursor's point): the range is
                # set here, from the finite values (fit all or steady state, the Axes choice).
                y_range = pd.y_range(mode)
                self._ranges.append(y_range)
                scales = y_scales(*y_range)
                self.plots.append(
                    self.client.gui.add_uplot(
                        pd.arrays(*y_range),
                        tuple(series),
                        title=f"{pd.title} · replay",
                        scales=scales,
                        axes=axes_style(f),
                        height=PLOT_HEIGHT,
                        legend=LEGEND,
                    )
                )

    def redraw_plots(self) -> None:
        """The Axes choice changed: the replay's plots again, with the new ranges."""
        if self.comparison is not None and self.clock is not None:
            with self.lock:
                self._make_plots(self.comparison, self.clock.t)
            if self.player is not None:
                self.player.redraw()

    def draw(self, t: float) -> None:
        """The replay at time t: a's arm, b's ghost, every plot's cursor (player thread)."""
        with self.lock:
            comparison, world = self.comparison, self._world
            if comparison is None or world is None:
                return
            frame = comparison.frame(t)
            self.scene.show_frame(world, frame)
            cursor = comparison.cursor_index(t)
            if cursor != self.shown_cursor or self.shown_t is None:
                for plot, pd, rng in zip(
                    self.plots, comparison.plots(t), self._ranges, strict=True
                ):
                    plot.data = pd.arrays(*rng)
                self.shown_cursor = cursor
            if abs(float(self.time.value) - frame.t) > 0.5 * float(self.time.step):
                set_value(self.time, round(frame.t, 6))  # the slider follows a playing replay
            self.live_panel.show_orientation(self.scene.last_orientation)
            self._show_sliding(comparison, frame.t)
            self.shown_t = frame.t
            self._describe(frame.t)

    def _show_sliding(self, comparison: Comparison, t: float) -> None:
        """The Sliding mode tab from the replayed run's recorded columns up to t (the live
        run's views, fed by the replay: app.ui.sliding_plots)."""
        a = comparison.a  # fed while hidden too: ticking Show draws the replay's samples
        self.live_panel.sliding.show(
            a.sliding(t), f"Replay of run **{md_text(a.run_id)}** at t = {t:.3f} s"
        )

    def _describe(self, t: float | None = None) -> None:
        c = self.comparison
        if c is None:
            return
        a, b = c.a, c.b
        lines = [
            f"Replaying **{md_text(a.run_id)}** ({md_text(a.preset.name)}, "
            f"{md_text(a.controller)}, {a.duration:g} s)"
        ]
        for run in (a, b):
            if run is not None and run.decimation:
                dec = run.decimation
                lines.append(
                    f"⚠ run **{md_text(run.run_id)}** holds **{md_text(decimation_text(dec))}** "
                    f"({count(dec['kept'])} rows, with the first, the last and those around "
                    "each change): imported from a bundle decimated to fit its size limit"
                )
        if b is not None:
            what = (
                "a − b plotted"
                if c.difference
                else "dotted and lighter in the plots, ghost arm in blue"
            )
            lines.append(
                f"compared with **{md_text(b.run_id)}** ({md_text(b.preset.name)}, "
                f"{md_text(b.controller)}): {what}"
            )
        if t is not None:
            lines.append(f"replay t = **{t:.3f} s**")
        events = [e for e in a.events if not (e.get("kind") == "load" and e.get("t") == 0.0)]
        if events:
            lines.append(
                "events (vertical lines in the plots, coloured by kind): "
                + "; ".join(
                    f"{float(e['t']):.2f} s {md_text(e.get('kind', ''), 40)}" for e in events[:12]
                )
            )
        lines.append(
            f"download: [trace.csv](/api/runs/{a.run_id}/trace.csv)"
            f" · [trace.npz](/api/runs/{a.run_id}/trace.npz)"
            f" · [bundle.zip](/api/runs/{a.run_id}/bundle.zip) (at most 10 MB)"
            f" · [every sample](/api/runs/{a.run_id}/bundle.zip?full=true)"
            f" · [status](/api/runs/{a.run_id})"
        )
        content = "  \n".join(lines)
        if self.info.content != content:
            self.info.content = content
