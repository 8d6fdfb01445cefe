//! The integration tests that can share one process, as one test binary.
//!
//! Each module is one of the files beside this one (`tests/NAME.rs`, its own
//! `//!` says what it proves; tests/README.md has the map). They were one
//! binary each; linked one by one with the release profile's LTO, the 23
//! binaries took most of `cargo test --release`'s build (1917 of the 2228
//! unit-seconds of a cold build, `cargo test --release --no-run --timings`).
//! Run one file's tests with `cargo test --release --test integration NAME::`.
//!
//! Three files stay binaries of their own, because they change the process:
//! `control_props` and `dbc_checksum_alloc` install a counting global
//! allocator (`alloc_count`), and `service_signals` sets `NOTIFY_SOCKET`.

mod support;

mod actuator_test;
mod config_props;
mod daemon_config;
mod daemon_lockstep;
mod daemon_reload;
mod daemon_split;
mod daemon_timer;
mod dbc_load;
mod dbc_props;
mod dbc_vehicles;
mod decode_cli;
mod dtc_cli;
mod hostile_bus;
mod hostile_findings;
mod hostile_secoc;
mod hostile_timer;
mod live_bus;
mod lockstep_cli;
mod offline_stepper;
mod refspeed;
mod replay;
mod reproduce;
mod tx_deadline;
mod uds_isotp;

/// With `autotests = false` a new `tests/NAME.rs` that is neither a module
/// here nor a `[[test]]` of Cargo.toml would never be built: refuse that.
#[test]
fn every_test_file_is_built() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let here = std::fs::read_to_string(root.join("tests/integration.rs")).unwrap();
    let cargo = std::fs::read_to_string(root.join("Cargo.toml")).unwrap();
    let mut missing = vec![];
    for e in std::fs::read_dir(root.join("tests")).unwrap() {
        let p = e.unwrap().path();
        let Some(name) = p.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some(stem) = name.strip_suffix(".rs") else {
            continue;
        };
        if stem == "integration"
            || here.contains(&format!("\nmod {stem};\n"))
            || cargo.contains(&format!("path = \"tests/{name}\""))
        {
            continue;
        }
        missing.push(name.to_string());
    }
    assert!(
        missing.is_empty(),
        "tests/ files that no test target builds: {missing:?}"
    );
}
