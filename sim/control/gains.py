"""The gains of Section 3: validated on construction, packed by name for the kernels.

Each gain names the equation that asks it to be positive (definite); a refused value raises
GainError naming the gain, the value and the rule.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]


class GainError(ValueError):
    """A gain that the paper's stability analysis does not allow (names the gain and the rule)."""

    def __init__(self, name: str, value: object, rule: str) -> None:
        shown = repr(value)
        if len(shown) > 60:  # a refusal never echoes a huge input back
            shown = shown[:57] + "..."
        super().__init__(f"gain {name} = {shown} is not allowed: {rule}")
        self.name = name
        self.value = value
        self.rule = rule


# Which equation asks each gain to be positive (definite); used in messages and the GUI's hints.
GAIN_EQUATIONS: dict[str, str] = {
    "Kp": "K_p > 0, eq. (40)",
    "lambda_x": "Lambda_x > 0, eqs. (16), (24), (29)",
    "lambda_z": "Lambda_z > 0, eqs. (24), (37)",
    "k_gamma": "K_gamma > 0, eq. (29)",
    "k_beta": "K_beta > 0, eq. (31)",
    "xi1": "xi_1 > 0, eq. (40)",
    "xi2": "xi_2 > 0, eq. (16)",
    "kd": "k_d > 0, eq. (24)",
    "k1": "k_1 > 0, eq. (30)",
    "k_eps": "k_eps > 0, eq. (44)",
    "K_D0": "K_D0 > 0, eq. (46)",
    "K_P0": "K_P0 > 0, eq. (46)",
}
#: Largest magnitude of any gain entry: far above every value of the paper (Lambda_x = 11 000
#: in Section 5) and of the GUI's sliders (1e5), and small enough that a step of the loop cannot
#: overflow before the divergence checks of sim.engine.runner see it.
GAIN_MAX = 1e7
#: Gains the paper's Remark 5.1 lets a student set to zero (the integral terms, switched on last).
MAY_BE_ZERO = frozenset({"k_gamma", "k_beta"})


@dataclass(frozen=True)
class Gains:
    """The gains of Section 3 (diagonal matrices as 6-vectors), validated on construction.

    Defaults are those of Section 5 (T = 0.1 ms); Section 4.1's are `Gains.section4()`.
    K_D0 and K_P0 are used only by the second-order orientation baseline (eq. 46).
    """

    Kp: tuple[float, ...] = (0.75,) * 6  # eq. (40) [V s/rad]
    lambda_x: tuple[float, ...] = (11000.0,) * 6  # Lambda_x, eq. (16) [1/s]
    lambda_z: tuple[float, ...] = (5000.0,) * 6  # Lambda_z, eq. (24) [1/s]
    k_gamma: tuple[float, ...] = (1.5,) * 6  # K_gamma, eq. (29) [m/s^2] (rows 4-6: rad/s^2)
    k_beta: tuple[float, ...] = (0.5,) * 6  # K_beta, eq. (31) [s/m] (rows 4-6: s/rad)
    xi1: float = 20.0  # eq. (40)
    xi2: float = 20.0  # eq. (16)
    kd: float = 5000.0  # eq. (24) [1/s]
    k1: float = 0.001  # eq. (30) [1/s]
    k_eps: float = 5.0  # eq. (44) [1/s]
    # eq. (46), the lab's choice: critically damped at 5 rad/s, as fast as eq. (45) with
    # k_eps = 5 (Section 5). Much stiffer values (K_P0 = 400) outrun the observer's estimate of
    # omega_n and the orientation diverges.
    K_D0: tuple[float, ...] = (10.0,) * 3  # [1/s]
    K_P0: tuple[float, ...] = (25.0,) * 3  # [1/s^2]

    VECTOR_GAINS: ClassVar[frozenset[str]] = frozenset(
        {"Kp", "lambda_x", "lambda_z", "k_gamma", "k_beta", "K_D0", "K_P0"}
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            name = f.name
            raw = getattr(self, name)
            size = 3 if name in ("K_D0", "K_P0") else 6
            if isinstance(raw, bool) or (
                isinstance(raw, tuple | list) and any(isinstance(v, bool) for v in raw)
            ):
                raise GainError(name, raw, "needs a number, not true/false")
            if name in self.VECTOR_GAINS:
                try:
                    arr = np.broadcast_to(np.asarray(raw, dtype=float), (size,))
                except (ValueError, TypeError, OverflowError) as exc:
                    raise GainError(name, raw, f"needs a number or {size} numbers") from exc
                value: Any = tuple(float(v) for v in arr)
                object.__setattr__(self, name, value)
                values = arr
            else:
                try:
                    value = float(raw)
                except (ValueError, TypeError, OverflowError) as exc:
                    raise GainError(name, raw, "needs a number") from exc
                object.__setattr__(self, name, value)
                values = np.array([value])
            if not np.all(np.isfinite(values)):
                raise GainError(name, raw, "must be finite")
            if name in MAY_BE_ZERO:
                if np.any(values < 0.0):
                    raise GainError(name, raw, GAIN_EQUATIONS[name].replace("> 0", ">= 0"))
            elif np.any(values <= 0.0):
                raise GainError(name, raw, GAIN_EQUATIONS[name])
            if np.any(values > GAIN_MAX):
                raise GainError(name, raw, f"at most {GAIN_MAX:g} (an absurd magnitude)")

    @classmethod
    def section4(cls) -> Gains:
        """The gains of Section 4.1 (T = 10 ms), as printed."""
        return cls(
            Kp=(2.625, 1.5, 2.625, 2.625, 2.0, 2.625),
            lambda_x=(46.5, 44.0, 47.0, 46.5, 44.0, 46.5),
            lambda_z=(45.0,) * 6,
            k_gamma=(0.07, 0.07, 0.07, 0.7, 0.7, 0.07),
            k_beta=(20.0, 19.0, 20.0, 19.0, 19.0, 19.0),
            xi1=10.7,
            xi2=0.00001,
            kd=100.0,
            k1=0.001,
            k_eps=0.001,
        )

    @classmethod
    def section4_lab(cls) -> Gains:
        """This lab's gains for T = 10 ms: the printed Section 4.1 set diverges on the plant.

        On the Appendix B plant the printed set is unstable even holding still (a 0.45 Hz
        integral-driven oscillation of the wrist; see docs/section4_gains.md): the motors make
        each joint a velocity source of speed c_i = Kp_i (D_n^-1 D_K)_i / (D + D_n^-1 D_f)_i
        per unit of s_o, twenty times slower on joints 4-5 than elsewhere. Kp is chosen per joint
        so that every c_i = 0.5 (Cartesian loop gain c I); then kd, lambda_z, xi1 and k_eps were
        tuned in the order of Remark 5.1. lambda_x, k_gamma, k_beta, xi2, k1 are as printed.
        """
        return cls(
            Kp=(7.23, 7.22, 7.22, 60.6, 60.0, 3.44),
            lambda_x=(46.5, 44.0, 47.0, 46.5, 44.0, 46.5),
            lambda_z=(70.0,) * 6,
            k_gamma=(0.07, 0.07, 0.07, 0.7, 0.7, 0.07),
            k_beta=(20.0, 19.0, 20.0, 19.0, 19.0, 19.0),
            xi1=40.0,
            xi2=1e-5,
            kd=75.0,
            k1=0.001,
            k_eps=0.5,
        )

    @classmethod
    def section5(cls) -> Gains:
        """The gains of Section 5 (T = 0.1 ms), as printed."""
        return cls()

    def with_values(self, **changes: object) -> Gains:
        """A copy with some gains changed (a scalar sets all entries of a diagonal gain)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise GainError(", ".join(sorted(unknown)), None, "is not a gain of Section 3")
        return replace(self, **changes)  # type: ignore[arg-type]

    def vec(self, name: str) -> Vector:
        return np.asarray(getattr(self, name), dtype=float)

    def params(self) -> GainParams:
        """The gains as the controller kernel reads them (by name)."""
        return GainParams(
            Kp=self.vec("Kp"), lambda_x=self.vec("lambda_x"), lambda_z=self.vec("lambda_z"),
            k_gamma=self.vec("k_gamma"), k_beta=self.vec("k_beta"), K_D0=self.vec("K_D0"),
            K_P0=self.vec("K_P0"), xi1=self.xi1, xi2=self.xi2, kd=self.kd, k1=self.k1,
            k_eps=self.k_eps,
        )  # fmt: skip


class GainParams(NamedTuple):
    """The gains of Section 3 as the kernels read them (diagonal gains as arrays)."""

    Kp: Vector  # (6,) eq. (40)
    lambda_x: Vector  # (6,) eqs. (16), (24), (29)
    lambda_z: Vector  # (6,) eqs. (24), (37)
    k_gamma: Vector  # (6,) eq. (29)
    k_beta: Vector  # (6,) eq. (31)
    K_D0: Vector  # (3,) eq. (46)
    K_P0: Vector  # (3,) eq. (46)
    xi1: float  # eq. (40)
    xi2: float  # eq. (16)
    kd: float  # eq. (24)
    k1: float  # eq. (30)
    k_eps: float  # eq. (44)
