"""Wheel-speed sensors: what a car's brake ECU puts on the bus, and how often (issue 17).

Why a model at all: absd was first tested on the exact wheel speed every 1 ms. A car's bus
carries wheel speeds at 50-100 Hz, computed from a tone ring, and a tone ring's error is not
white noise (../shared/reference/two-time-scale-abs.md, "When the wheel speeds come slower than
the loop"): every tooth has its own pitch error, repeating every revolution; the speed is only
known when an edge passes and is held in between; at low speed the edges stop coming, so the
reading lags and finally falls to zero. A plausibility check that judges one-sample jumps
trips on exactly these, so the plant has to produce them rather than gaussian noise.

Two models, the same interface (``WheelSensors``):

- ``ideal`` (the default, the plant's behaviour before issue 17): the wheel's true angular
  speed at the moment the frame is sent, plus the scenario's optional gaussian ``noise_radps``
  (drawn by the plant, so runs with noise keep their random sequence);
- ``tone_ring``: ``teeth`` teeth (default 48) whose pitches carry a fixed error pattern, seeded
  per wheel, scaled to exactly ``pitch_error_rms`` (default 0.3 %) of the nominal pitch and
  summing to a full turn (the ring closes); the ECU knows only the nominal pitch 2 pi / N. The
  wheel angle is integrated from the true wheel speed every plant substep (speed taken linear
  across the substep, so the angle is the trapezoid and the edge time inside the substep is the
  root of that quadratic). Reading = nominal pitch / time between the last two edges, held
  until the next edge; once the time since the last edge exceeds that last period the reading
  is nominal pitch / time since the last edge (an upper bound on the speed, and it falls); when
  that span exceeds ``dropout_s`` (default 60 ms without an edge: about 2.2 rad/s, 2.4 km/h on a
  0.31 m wheel with 48 teeth) the sensor reports 0.0, as a real one does below its minimum
  edge rate.

``rate_hz`` (default 1000; 100 and 50 are the cars' rates): WHEEL_SPEEDS goes out every
1000 / rate_hz plant steps, with the latest reading of each wheel. The plant still integrates at
1 kHz; VEHICLE_MOTION and DRIVER_BRAKE stay at 10 ms.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, fields

MODELS = ("ideal", "tone_ring")
PLANT_RATE_HZ = 1000.0  # one plant step per ms (runner.DT)


@dataclass
class SensorParams:
    """The wheel-speed sensors of a scenario ([sensors] table; noise_radps and seed stay on the
    Scenario, as before)."""

    model: str = "ideal"
    rate_hz: float = 1000.0
    teeth: int = 48
    pitch_error_rms: float = 0.003  # fraction of the nominal tooth pitch
    dropout_s: float = 0.060  # no edge for this long: the sensor reports 0.0

    def __post_init__(self):
        self.validate("[sensors]")

    def validate(self, where: str) -> None:
        if self.model not in MODELS:
            raise ValueError(f"{where}.model: one of {', '.join(MODELS)}, not {self.model!r}")
        every = PLANT_RATE_HZ / self.rate_hz if self.rate_hz > 0 else 0.0
        if not (every >= 1.0 and abs(every - round(every)) < 1e-9):
            raise ValueError(f"{where}.rate_hz: {self.rate_hz} must divide the plant's 1000 Hz (1000, 100, 50, ...)")
        if isinstance(self.teeth, bool) or not isinstance(self.teeth, int) or not 4 <= self.teeth <= 1000:
            raise ValueError(f"{where}.teeth: an integer in [4, 1000], not {self.teeth!r}")
        if not 0.0 <= self.pitch_error_rms < 0.1:
            raise ValueError(f"{where}.pitch_error_rms: a fraction of the pitch in [0, 0.1), not {self.pitch_error_rms}")
        if not 0.0 < self.dropout_s <= 10.0:
            raise ValueError(f"{where}.dropout_s: in (0, 10] s, not {self.dropout_s}")

    @classmethod
    def keys(cls) -> set[str]:
        return {f.name for f in fields(cls)}

    @property
    def every_steps(self) -> int:
        """Plant steps between two WHEEL_SPEEDS frames."""
        return round(PLANT_RATE_HZ / self.rate_hz)


def pitch_pattern(teeth: int, rms: float, rng: random.Random) -> list[float]:
    """Tooth pitches (rad) of one ring: nominal x (1 + e_i), the e_i gaussian with the mean
    removed and scaled to exactly ``rms`` (a specific ring, with the stated error), so the
    pitches sum to a full turn."""
    nominal = 2.0 * math.pi / teeth
    e = [rng.gauss(0.0, 1.0) for _ in range(teeth)]
    mean = sum(e) / teeth
    e = [x - mean for x in e]
    norm = math.sqrt(sum(x * x for x in e) / teeth)
    k = rms / norm if norm > 0.0 else 0.0
    return [nominal * (1.0 + x * k) for x in e]


class ToneRing:
    """One wheel's tone ring and the ECU's edge timing (see the module doc)."""

    def __init__(self, pitches: list[float], dropout_s: float, omega0: float, t0: float):
        self.pitch = pitches
        self.nominal = 2.0 * math.pi / len(pitches)
        self.dropout_s = dropout_s
        self.tooth = 0  # the tooth now passing the pickup
        self.phase = 0.0  # angle of it already past (rad); an edge at t0
        self.t_edge = t0
        # the previous tooth passed at the initial speed: a rolling car has a reading at once
        self.period = pitches[-1] / omega0 if omega0 > 0.0 else math.inf
        self.edges = 0

    def advance(self, t_end: float, h: float, w0: float, w1: float) -> None:
        """Turn the ring through one substep ending at t_end, the speed going from w0 to w1."""
        d = 0.5 * (w0 + w1) * h
        need = self.pitch[self.tooth] - self.phase
        if d < need:
            self.phase += d if d > 0.0 else 0.0
            return
        a = (w1 - w0) / (2.0 * h)  # angle(tau) = w0 tau + a tau^2
        s = need
        n = len(self.pitch)
        while s <= d:
            disc = w0 * w0 + 4.0 * a * s
            tau = 2.0 * s / (w0 + math.sqrt(disc if disc > 0.0 else 0.0))
            te = t_end - h + tau
            self.period = te - self.t_edge
            self.t_edge = te
            self.edges += 1
            self.tooth = (self.tooth + 1) % n
            s += self.pitch[self.tooth]
        self.phase = self.pitch[self.tooth] - (s - d)

    def value(self, t: float) -> float:
        """The ECU's speed (rad/s) at time t: held, decaying, or 0.0 after the dropout."""
        span = t - self.t_edge
        if span < self.period:
            span = self.period
        return 0.0 if span > self.dropout_s else self.nominal / span


class WheelSensors:
    """The four wheel-speed sensors of a plant: when a frame is due, and what it carries."""

    def __init__(self, params: SensorParams, seed: int, omega0: list[float], t0: float):
        self.p = params
        self.rings: list[ToneRing] | None = None
        if params.model == "tone_ring":
            self.rings = [ToneRing(pitch_pattern(params.teeth, params.pitch_error_rms,
                                                 random.Random(f"tone-ring-{seed}-{i}")),
                                   params.dropout_s, omega0[i], t0) for i in range(4)]

    def due(self, k: int) -> bool:
        """Does plant step k send WHEEL_SPEEDS?"""
        return k % self.p.every_steps == 0

    def substep(self, t_end: float, h: float, before: list[float], after: list[float]) -> None:
        """Vehicle substep hook: the wheels went from ``before`` to ``after`` (rad/s)."""
        for ring, w0, w1 in zip(self.rings, before, after):
            ring.advance(t_end, h, w0, w1)

    def read(self, t: float, omega: list[float]) -> list[float]:
        """Each wheel's reading at time t (rad/s); omega is the true speed (the ideal sensor)."""
        if self.rings is None:
            return list(omega)
        return [r.value(t) for r in self.rings]
