//! The tests of `absd replay`, `absd report` and `absd monitor` (issue 12), in one test binary:
//! each integration-test binary links all of absd, so one binary instead of four saves minutes
//! of build time in `tests/run-all`.
//!
//! - `replay_cli`: the replay command on captures of the live daemon (memory bus), candump and
//!   ASC; tampered, what-if and broken captures;
//! - `replay_props`: mangled and random captures never panic, errors name an existing line;
//! - `monitor_view`: the monitor's cells on ratatui's TestBackend from the recorded e2e capture;
//! - `report_html`: the report page's figures and summary against the frames.

#[path = "viewing/monitor_view.rs"]
mod monitor_view;
#[path = "viewing/replay_cli.rs"]
mod replay_cli;
#[path = "viewing/replay_props.rs"]
mod replay_props;
#[path = "viewing/report_html.rs"]
mod report_html;
