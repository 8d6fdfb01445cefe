"""The test matrix of issue 8: vehicles x tyre families x hydraulics x surfaces, absd against
the oracle (every wheel at its surface's peak slip) and against no ABS.

Why a matrix: a controller tuned on one plant can meet every figure on that plant and fail on
the next car; the targets are judged per cell, with absd configured from each car's data sheet
(never tuned per cell). Layout: ``cells`` (what a cell is and which cells exist), ``config``
(absd's configuration of a cell, generated from the data sheet), ``transport`` (how absd is
driven: the lockstep pipe, vcan0, or not at all), ``judge`` (per-cell figures and the issue's
targets), ``run`` (the command: ``tests/matrix/run --help``).

Issue 17 (the plant sends what a real car sends) adds sweeps on top of that base, each cell
with absd, without ABS and the oracle (the same car with ideal actuation and the true brake
gains): wheel-speed rate (absd's 1 kHz timer loop over the pipe's ticks, or stepping at the
car's rate), the tone-ring sensor, brake-gain error, the checkerboard road
(``tests/matrix/run --sweep rate,sensor,gain,checkerboard``; cells.py has what each covers).
"""
