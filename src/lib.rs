//! absd: an anti-lock braking service daemon for SocketCAN.
//!
//! The crate is a library with a thin binary on top, so that every part that
//! decides something (codec, controllers, estimators, supervisor) can be tested
//! without a CAN socket. ARCHITECTURE.md has the map and the invariants.

pub mod frame;
// Reading config, DBC and scenario files: regular files only, size limits.
pub mod files;

// DBC loading and the compiled, allocation-free signal codec.
pub mod dbc;
// Frame protection (end-to-end CRC, vehicle checksums, SecOC) and the
// per-frame integrity verdict of received frames.
pub mod protection;
// Parsing candump output (log and human formats).
pub mod candump;
// Whole captures (candump, Vector ASC) for replay, report and monitor.
pub mod capture;

// The brake actuator model (dead time, lag, rate limits), shared by the
// actuator-aware controller and the simulators' plants.
pub mod actuator;
// Per-wheel slip controllers behind one interface; no I/O.
pub mod control;
// Estimators: vehicle reference speed, slip of peak friction.
pub mod estimate;
// Offline closed-loop quarter-car simulator (`absd sim`).
pub mod sim;

// The compiled tables the loop runs (message slots, codecs, input places),
// produced by `config::resolve`, run by `runtime`.
pub mod plan;
// Daemon configuration (TOML via the config crate, env overrides).
pub mod config;
// CAN I/O: SocketCAN and an in-memory bus for tests.
pub mod can_io;
// Safety supervisor: freshness, E2E checks, plausibility, degradation.
pub mod supervisor;
// The 1 kHz control loop, trigger modes, status, telemetry, lifecycle.
pub mod diag;
// The UDS (ISO 14229-1) server over kernel ISO-TP: below runtime, which wires it.
pub mod runtime;
pub mod uds;

// `absd monitor`: decoded bus state -> the text of a terminal view.
pub mod monitor;
// `absd report`: a capture -> one HTML page with SVG plots.
pub mod report;
