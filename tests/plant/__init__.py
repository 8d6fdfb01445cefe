"""The python-can plant: a four-wheel car that absd brakes over a real CAN socket.

Run from the repository root as ``python -m tests.plant run tests/scenarios/wet_cobblestone.toml
--channel vcan0`` (``python -m tests.plant --help`` lists the options). The e2e suite and
tests/run_scenarios.py import it as the package ``tests.plant``.

Layout: ``tyre`` (Burckhardt curves, combined slip), ``road`` (surface per wheel),
``vehicle`` (planar body, wheels, load transfer), ``brakes`` (hydraulic lag, rate limits,
fallback), ``driver`` (panic pedal, lane keeper), ``sensors`` (wheel-speed rate, ideal and
tone-ring sensors), ``codec`` (DBC frames, CRC-8, alive counters), ``runner`` (lockstep and
realtime loops on python-can), ``pipe`` (the same against `absd lockstep`, frame mode and
timer-mode ticks), ``metrics``, ``plot``, ``scenario`` (TOML files), ``standin`` (a Python
pass-through test double for absd), ``cli``. Every module but ``runner``/``pipe``/``standin``
is pure and testable without a bus.
"""
