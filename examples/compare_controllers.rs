//! Prints the comparison tables of docs/control-law.md: stopping distance as a ratio to the
//! ideal v0²/(2 g μ_peak), quarter car from 10 m/s (last table 30 m/s), 2000 N m demand, 1 ms
//! control period, plant RK4 at 10 kHz, on the seven surfaces of the sheet.
//!
//! `cargo run --release --example compare_controllers [-- --write docs/control-law.md]`
//!
//! With `--write FILE` the first two tables (ideal actuator; lag) also replace the blocks
//! `<!-- table:compare-ideal ...-->` … `<!-- /table:compare-ideal -->` and `compare-lag` in FILE
//! (the same markers as tests/doc_table.py writes; they must be in FILE once each), so that the
//! doc's figures are this program's output.
//!
//! The last table repeats the main cases from 30 m/s, where nothing was tuned.
//!
//! Columns: "paper" is the two-time-scale law with the paper's numerical
//! gains (k1 1000, ε 0.001, λr 0.15); "aware" is the actuator-aware variant
//! with the sheet's k1 300, ε 0.003 and its actuator model set to the plant's
//! actuator; "adaptive" is the paper's law with `slip_ref = "adaptive"`;
//! "adaptive+aware" combines both. "10ms" = first-order lag of 10 ms,
//! "20+2ms" = 20 ms lag plus 2 ms dead time, between command and wheel.

use absd::actuator::ActuatorConfig;
use absd::control::presets::{self, adaptive, paper, pid, rule_based};
use absd::control::{ControllerConfig, PassThroughConfig, SlipRef};
use absd::sim::tyre::Surface;
use absd::sim::{run_with, Scenario};

fn lag(lag_s: f64, dead_time_s: f64) -> ActuatorConfig {
    ActuatorConfig {
        lag_s,
        dead_time_s,
        ..ActuatorConfig::default()
    }
}

fn aware(model: ActuatorConfig, slip_ref: SlipRef) -> ControllerConfig {
    presets::actuator_aware(model.lag_s, model.dead_time_s, slip_ref)
}

fn ratio(surface: Surface, ctl: ControllerConfig, plant: Option<ActuatorConfig>, v0: f64) -> f64 {
    let mut sc = Scenario::paper(surface, ctl);
    sc.actuator = plant;
    sc.initial_speed_mps = v0;
    let r = run_with(&sc, false).expect("valid scenario");
    r.metrics.ratio.expect("uniform road")
}

type Column = (String, ControllerConfig, Option<ActuatorConfig>);

/// Prints the table of these columns from v0 and returns it.
fn table(columns: &[Column], v0: f64) -> String {
    use std::fmt::Write;
    let mut out = String::from("| surface | ideal (m) |");
    for (name, _, _) in columns {
        let _ = write!(out, " {name} |");
    }
    out.push_str("\n|---|---:|");
    out.push_str(&"---:|".repeat(columns.len()));
    out.push('\n');
    let mut worst = vec![0.0f64; columns.len()];
    for s in Surface::ALL {
        let mut sc = Scenario::paper(s, paper());
        sc.initial_speed_mps = v0;
        let ideal = sc.ideal_distance_m().unwrap_or(f64::NAN);
        let _ = write!(out, "| {s} | {ideal:.2} |");
        for (i, (_, ctl, plant)) in columns.iter().enumerate() {
            let r = ratio(s, ctl.clone(), *plant, v0);
            worst[i] = worst[i].max(r);
            let _ = write!(out, " {r:.3} |");
        }
        out.push('\n');
    }
    out.push_str("| worst | |");
    for w in worst {
        let _ = write!(out, " {w:.3} |");
    }
    out.push('\n');
    print!("{out}");
    out
}

const WRITE_CMD: &str =
    "`cargo run --release --example compare_controllers -- --write docs/control-law.md`";

/// `text` with the block `name`'s content replaced by `body` (tests/doc_table.py's rules: one
/// opening marker at a line start, one closing marker after it).
fn replace_block(text: &str, name: &str, body: &str) -> Result<String, String> {
    let open = format!("<!-- table:{name} ");
    let close = format!("<!-- /table:{name} -->");
    let starts: Vec<usize> = text
        .match_indices(&open)
        .map(|(i, _)| i)
        .filter(|&i| i == 0 || text.as_bytes()[i - 1] == b'\n')
        .collect();
    let (s, e) = match (starts.as_slice(), text.matches(&close).count()) {
        ([s], 1) => (*s, text.find(&close).unwrap_or(0)),
        _ => return Err(format!("expected one `{open}...-->` and one `{close}`")),
    };
    let opened = text[s..].find("-->\n").is_some_and(|i| s + i + 4 <= e);
    if !opened {
        return Err(format!("`{close}` does not follow `{open}...-->`"));
    }
    Ok(format!(
        "{}<!-- table:{name} written by {WRITE_CMD}; do not edit by hand -->\n\n{}\n\n{}",
        &text[..s],
        body.trim_matches('\n'),
        &text[e..]
    ))
}

fn write_blocks(path: &str, blocks: &[(&str, &str)]) -> Result<(), String> {
    let mut text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    for (name, body) in blocks {
        text =
            replace_block(&text, name, body).map_err(|e| format!("{path}: table {name}: {e}"))?;
    }
    std::fs::write(path, text).map_err(|e| format!("{path}: {e}"))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let write_to = match args.as_slice() {
        [] => None,
        [flag, path] if flag == "--write" => Some(path.clone()),
        _ => {
            eprintln!("usage: compare_controllers [--write docs/control-law.md]");
            std::process::exit(64);
        }
    };
    let none = ControllerConfig::PassThrough(PassThroughConfig {});
    let pid = pid();
    let rule = rule_based();
    let l10 = lag(0.010, 0.0);
    let l20 = lag(0.020, 0.002);
    let c = |n: &str, ctl: &ControllerConfig, a: Option<ActuatorConfig>| -> Column {
        (n.to_string(), ctl.clone(), a)
    };

    println!("### Ideal actuator\n");
    let ideal = table(
        &[
            c("no ABS", &none, None),
            c("paper", &paper(), None),
            c("PID", &pid, None),
            c("rule-based", &rule, None),
            c("adaptive", &adaptive(), None),
        ],
        10.0,
    );

    println!("\n### 10 ms lag, and 20 ms lag + 2 ms dead time\n");
    let lagged = table(
        &[
            c("paper 10ms", &paper(), Some(l10)),
            c("PID 10ms", &pid, Some(l10)),
            c("rule-based 10ms", &rule, Some(l10)),
            c("adaptive 10ms", &adaptive(), Some(l10)),
            c("aware 10ms", &aware(l10, SlipRef::Fixed(0.15)), Some(l10)),
            c(
                "adaptive+aware 10ms",
                &aware(l10, SlipRef::Adaptive),
                Some(l10),
            ),
            c("paper 20+2ms", &paper(), Some(l20)),
            c("aware 20+2ms", &aware(l20, SlipRef::Fixed(0.15)), Some(l20)),
            c(
                "adaptive+aware 20+2ms",
                &aware(l20, SlipRef::Adaptive),
                Some(l20),
            ),
        ],
        10.0,
    );

    println!("\n### Actuator-aware with a wrong actuator model (model -> plant)\n");
    table(
        &[
            c(
                "10ms -> 5ms",
                &aware(l10, SlipRef::Fixed(0.15)),
                Some(lag(0.005, 0.0)),
            ),
            c(
                "10ms -> 15ms",
                &aware(l10, SlipRef::Fixed(0.15)),
                Some(lag(0.015, 0.0)),
            ),
            c(
                "20+2 -> 10+1",
                &aware(l20, SlipRef::Fixed(0.15)),
                Some(lag(0.010, 0.001)),
            ),
            c(
                "20+2 -> 30+3",
                &aware(l20, SlipRef::Fixed(0.15)),
                Some(lag(0.030, 0.003)),
            ),
            c("paper 15ms", &paper(), Some(lag(0.015, 0.0))),
            c("paper 30+3ms", &paper(), Some(lag(0.030, 0.003))),
        ],
        10.0,
    );

    println!("\n### From 30 m/s (nothing was tuned at this speed)\n");
    table(
        &[
            c("paper", &paper(), None),
            c("adaptive", &adaptive(), None),
            c("paper 10ms", &paper(), Some(l10)),
            c("aware 10ms", &aware(l10, SlipRef::Fixed(0.15)), Some(l10)),
            c("paper 20+2ms", &paper(), Some(l20)),
            c("aware 20+2ms", &aware(l20, SlipRef::Fixed(0.15)), Some(l20)),
        ],
        30.0,
    );

    println!("\n### Adaptive against fixed λr = 0.15, four decimals (ideal actuator, 10 m/s)\n");
    println!("| surface | fixed 0.15 | adaptive | difference |");
    println!("|---|---:|---:|---:|");
    for s in Surface::ALL {
        let f = ratio(s, paper(), None, 10.0);
        let a = ratio(s, adaptive(), None, 10.0);
        println!("| {s} | {f:.4} | {a:.4} | {:+.4} |", a - f);
    }
    if let Some(path) = write_to {
        let blocks = [
            ("compare-ideal", ideal.as_str()),
            ("compare-lag", lagged.as_str()),
        ];
        if let Err(e) = write_blocks(&path, &blocks) {
            eprintln!("compare_controllers: {e}");
            std::process::exit(1);
        }
        eprintln!("{path}: tables compare-ideal, compare-lag written");
    }
}
