"""ForceLab's simulation: the CRS A465, the paper's model-free controller and its experiments.

The names a user needs, from the subpackages that own them (docs/architecture.md):

    import sim
    trace = sim.run("sec5")                                  # a preset headless, to its end
    sim.run_metrics(trace)["p90_force_error"]   # the paper's measures, in N, mm, mrad
    s = sim.with_overrides(sim.get_preset("exp1"), {"mu": 0.3, "T": 0.005})
    run = sim.Timeline(s).then(2.9, sim.with_overrides(s, {"friction": "coulomb"}))
    sim.run_timeline(run)                                    # friction from t = 2.9 s on
    engine = sim.Engine(s)                                   # the one loop, stepped by hand
    engine.advance(100, sim.Recorder(s.n_samples))

`sim.SETTINGS` lists every setting by its flat name (unit, rule, equation); `sim.PRESETS` the
five experiments of Section 4 and the simulation of Section 5.
"""

from sim.control.gains import Gains
from sim.engine.loop import Engine
from sim.engine.runner import run, run_timeline
from sim.engine.trace import Event, Recorder, Trace
from sim.experiments import PRESETS, get_preset, with_overrides
from sim.model.friction import CoulombFriction, LuGreFriction, NoFriction, PaperFriction
from sim.model.robot import A465
from sim.spec import SETTINGS, Change, RunSettings, Timeline
from sim.study.metrics import run_metrics

__all__ = [
    "A465",
    "PRESETS",
    "SETTINGS",
    "Change",
    "CoulombFriction",
    "Engine",
    "Event",
    "Gains",
    "LuGreFriction",
    "NoFriction",
    "PaperFriction",
    "Recorder",
    "RunSettings",
    "Timeline",
    "Trace",
    "get_preset",
    "run",
    "run_metrics",
    "run_timeline",
    "with_overrides",
]
