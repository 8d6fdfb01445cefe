"""Road surface per wheel: uniform, split, jumps by time or position, checkerboard.

Why a function of (wheel position, time) instead of per-wheel fixed curves: split-mu boundaries
are where a drifting car crosses them, and position jumps must reach the front axle before the
rear one (a real high-to-low transition hits the axles 2.6 m apart). Ground frame: X forward
along the lane at t = 0, Y to the left, lane centre (and split boundary) at Y = 0.
Times are seconds since brake onset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .tyre import Curve


@dataclass
class Road:
    """kind: 'uniform' | 'split' | 'time_jumps' | 'position_jumps' | 'checkerboard'."""

    kind: str
    base: Curve
    other: Curve | None = None  # split: right side; checkerboard: the second cell type
    jumps: list[tuple[float, Curve]] = field(default_factory=list)  # sorted (at, curve)
    cell_length_m: float = 10.0
    cell_width_m: float = 1.5

    def curve_at(self, x: float, y: float, t: float) -> Curve:
        """The surface under a contact patch at ground position (x, y) at time t."""
        k = self.kind
        if k == "uniform":
            return self.base
        if k == "split":
            return self.base if y >= 0.0 else self.other  # type: ignore[return-value]
        if k == "time_jumps" or k == "position_jumps":
            at = t if k == "time_jumps" else x
            cur = self.base
            for where, curve in self.jumps:
                if at >= where:
                    cur = curve
                else:
                    break
            return cur
        # checkerboard, cell boundaries on Y = 0 so left and right wheels start on different cells
        ix = int(x // self.cell_length_m)
        iy = int(y // self.cell_width_m)
        return self.base if (ix + iy) % 2 == 0 else self.other  # type: ignore[return-value]

    def uniform_peak(self) -> float | None:
        """Peak mu if every wheel sees the same surface all the time, else None."""
        return self.base.peak()[1] if self.kind == "uniform" else None

    def peaks(self) -> list[float]:
        """Peak mu of every surface that appears on this road."""
        curves = [self.base] + ([self.other] if self.other else []) + [c for _, c in self.jumps]
        return [c.peak()[1] for c in curves]
