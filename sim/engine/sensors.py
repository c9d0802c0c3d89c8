"""What the controller can measure (Section 4): the joint angles q and the contact force lambda.

Ideal by default, as in the paper. The models, applied at every sample k in this order:

    q_m = res round(q / res)                         encoder quantisation, res [rad] (0: none)
    l_n = lambda + force_noise n_k, n_k ~ N(0, 1)    white noise on the force sensor [N]
    l_m(k) = l_m(k-1) + (1 - exp(-T / tau)) (l_n - l_m(k-1))    first-order low-pass, tau [s]
                                                     (0: none; l_m(0) = l_n(0))
    (q_c, l_c)(k) = (q_m, l_m)(k - d)                transport delay of d samples (0: none)

The delay acts last, on the wire: the measured values, as the encoders, the noise and the filter
made them at sample k, reach the controller at sample k + d. The controller therefore gets
(q_c, l_c) and never (q_m, l_m) of its own sample when d > 0; d is bounded by DELAY_MAX. The
delay is held in a ring of the last DELAY_MAX + 1 measured samples (q_m, l_m) in
SensorMemory.state, written at every sample. At t = 0 the ring is filled with the first
measurement (the state at rest, or wherever the run starts): before the run there is no other
history, so the first d samples all receive the measurement of t = 0.

A mid-run change of d (`Sensors.resume`) keeps the ring, and with it the noise stream and the
filter's state. A smaller d delivers fresher samples at once (the ones in between are never
delivered); a larger d holds the last sample delivered until the wire is full again: for the
first d_new - d_old samples after the change the controller receives that same sample again,
then the measurement of d_new samples earlier. The received signal never goes back in time.

This file owns the sensors' settings (`Sensors`), their packing for the kernel
(`SensorParams`), their memory (`SensorMemory`: the filter's state, the delay's ring and the
noise generator) and the kernel (`sensors_measure`), called by `Plant.measure` and by the
compiled loop alike. The noise is drawn in Python from numpy's seeded Generator (one standard
normal per sample, in blocks for the compiled loop: the same numbers either way) and scaled in
the kernel.

To add a sensor model (the delay above was added this way): a field of Sensors and SensorParams
(`params`), what it needs to remember in SensorMemory.state (its slots in the layout below,
sized in `Sensors.start`; `resume` says what to keep when the setting changes mid-run) and its
lines in sensors_measure. Then one `Setting(...)` entry in sim.spec's `_settings()` (group
"sensors") makes it a `--set` name, an API field, a lesson set-up key and a box of the lab's
Sensors form. The engine (sim.engine.loop) needs no change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.model.kernel import KERNEL

Vector = NDArray[np.float64]

#: The longest transport delay of the sensors [samples] (the ring holds DELAY_MAX + 1 samples).
DELAY_MAX = 50
#: Joint angles the encoders report (the A465's six joints).
JOINTS = 6
# SensorMemory.state's layout (numba freezes these module globals at compile time):
M_FILTER_ON = 0  # the low-pass filter has started (0/1)
M_FILTERED = 1  # its output l_m [N]
M_RING_ON = 2  # the delay's ring has been filled with the first measurement (0/1)
M_WRITE = 3  # the ring's row where sample k is written (k mod DELAY_MAX + 1)
M_RING = 4  # the ring: DELAY_MAX + 1 rows of (q_m [rad] x JOINTS, l_m [N])
RING_ROWS = DELAY_MAX + 1
RING_WIDTH = JOINTS + 1
MEMORY_SIZE = M_RING + RING_ROWS * RING_WIDTH


class SensorError(ValueError):
    """A sensor setting out of its range (names the setting and the rule)."""


class SensorParams(NamedTuple):
    """The sensors as the kernel reads them."""

    encoder_resolution: float  # [rad], 0 = ideal encoders
    force_noise: float  # [N] standard deviation, 0 = none
    filter_gain: float  # 1 - exp(-T / force_filter), 1 = no filter
    delay: int  # d [samples], 0 = none


class SensorMemory(NamedTuple):
    """What the sensors remember between samples (cleared by a reset)."""

    state: Vector  # the layout M_* above: filter, then the delay's ring
    rng: np.random.Generator  # the force noise's generator (Python side)


@dataclass(frozen=True)
class Sensors:
    """The sensor settings. encoder_resolution [rad] quantises q; force_noise [N] is the
    standard deviation of white noise on lambda; force_filter [s] the time constant of a
    first-order low-pass filter of the force sensor (0 = none); delay [samples] how many
    samples late q and lambda reach the controller (0 = none, at most DELAY_MAX); seed seeds
    the noise."""

    encoder_resolution: float = 0.0
    force_noise: float = 0.0
    force_filter: float = 0.0
    seed: int = 0
    delay: int = 0

    def __post_init__(self) -> None:
        for name in ("encoder_resolution", "force_noise", "force_filter"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise SensorError(f"sensor setting {name} = {value!r} must be a number >= 0")
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= DELAY_MAX:
            raise SensorError(
                f"sensor setting delay = {d!r} must be a whole number of samples, 0 to {DELAY_MAX}"
            )

    @property
    def is_ideal(self) -> bool:
        return (
            self.encoder_resolution == 0.0
            and self.force_noise == 0.0
            and not self.force_filter
            and self.delay == 0
        )

    def params(self, T: float) -> SensorParams:
        """Packed for the kernel at sampling time T [s]."""
        gain = 1.0 - math.exp(-T / self.force_filter) if self.force_filter > 0.0 else 1.0
        return SensorParams(
            float(self.encoder_resolution), float(self.force_noise), gain, int(self.delay)
        )

    def start(self) -> SensorMemory:
        """The sensors' memory at t = 0: nothing filtered, the ring empty (the first sample
        fills it), the noise generator at its seed."""
        return SensorMemory(np.zeros(MEMORY_SIZE), np.random.default_rng(self.seed))

    def resume(self, memory: SensorMemory, previous: Sensors) -> SensorMemory:
        """The memory to go on with when these settings replace `previous` during a run: the
        filter's state and the ring are kept (module docstring: a larger delay holds the last
        sample delivered); a new seed starts a new noise sequence."""
        state = memory.state.copy()
        if self.delay > previous.delay and state[M_RING_ON] != 0.0:
            ring = state[M_RING:].reshape(RING_ROWS, RING_WIDTH)
            w = int(state[M_WRITE])  # the row of the next sample k
            delivered = ring[(w - 1 - previous.delay) % RING_ROWS].copy()  # sample k-1-d_old
            # samples k - d_new .. k - 1 - d_old - 1 have not been delivered: they repeat it
            for j in range(w - self.delay, w - 1 - previous.delay):
                ring[j % RING_ROWS] = delivered
        rng = memory.rng if self.seed == previous.seed else np.random.default_rng(self.seed)
        return SensorMemory(state, rng)

    def noise(self, memory: SensorMemory, m: int) -> Vector:
        """The standard normals of the next m samples (zeros when there is no noise)."""
        if self.force_noise > 0.0:
            return memory.rng.standard_normal(m)
        return np.zeros(m)

    def measure(
        self, memory: SensorMemory, q: Vector, lam: float, T: float
    ) -> tuple[Vector, float]:
        """(q, lambda) as the sensors report them at this sample (one sample of the kernel)."""
        if len(q) != JOINTS:
            raise SensorError(f"the sensors read {JOINTS} joint angles, got {len(q)}")
        qm = np.empty(len(q))
        z = float(self.noise(memory, 1)[0])
        lam_m = sensors_measure(
            self.params(T), memory.state, np.ascontiguousarray(q, dtype=float), float(lam), z, qm
        )
        return qm, float(lam_m)


@njit(**KERNEL)
def sensors_measure(sp, state, q, lam, z, qm):
    """qm = q as the controller receives it; returns its lambda. z: this sample's N(0, 1).

    q has JOINTS entries; state is SensorMemory.state (layout M_*)."""
    n = q.shape[0]
    res = sp.encoder_resolution
    for i in range(n):
        qm[i] = np.round(q[i] / res) * res if res > 0.0 else q[i]  # q_m, quantised
    lam_m = lam + sp.force_noise * z if sp.force_noise > 0.0 else lam  # l_n, noisy
    if sp.filter_gain < 1.0:  # l_m, low-pass
        if state[M_FILTER_ON] == 0.0:
            state[M_FILTER_ON] = 1.0
            state[M_FILTERED] = lam_m
        state[M_FILTERED] = state[M_FILTERED] + sp.filter_gain * (lam_m - state[M_FILTERED])
        lam_m = state[M_FILTERED]
    # the transport delay: write (q_m, l_m)(k) in the ring, deliver (q_m, l_m)(k - d)
    if state[M_RING_ON] == 0.0:  # t = 0: the ring is filled with the first measurement
        state[M_RING_ON] = 1.0
        for r in range(RING_ROWS):
            for i in range(n):
                state[M_RING + r * RING_WIDTH + i] = qm[i]
            state[M_RING + r * RING_WIDTH + JOINTS] = lam_m
    w = int(state[M_WRITE])
    row = M_RING + w * RING_WIDTH
    for i in range(n):
        state[row + i] = qm[i]
    state[row + JOINTS] = lam_m
    state[M_WRITE] = (w + 1) % RING_ROWS
    if sp.delay == 0:
        return lam_m
    src = M_RING + ((w - sp.delay + RING_ROWS) % RING_ROWS) * RING_WIDTH
    for i in range(n):
        qm[i] = state[src + i]
    return state[src + JOINTS]
