//! `tonav sim --ablate`: success rates over seeds for the filter's delay mode, the
//! safety filter and the impedance law's velocity term (the paper's Tables I and II),
//! each under the condition that exercises it ([`tonav::mission::ablation`]).

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Arg, ArgMatches};
use tonav::mission::ablation::{AblationCondition, AblationVariant, run_cell};
use tonav::mission::{MissionConfig, MissionReport};
use tonav::sim::Scenario;

/// The pose a manipulation needs at Ready (issue 19): |lateral| <= 2 cm, |yaw| <= 2°,
/// |stand-off| <= 1.5 cm against the manipulation-ready pose.
const POSE_TOLERANCE: (f64, f64, f64) = (0.02, 2.0 * std::f64::consts::PI / 180.0, 0.015);

/// What one (condition, variant, task) cell collected over its seeds.
#[derive(Clone, Default)]
struct Cell {
    /// Why runs failed: the terminal safe stop's reason, or the failed task.
    failures: BTreeMap<String, u32>,
    runs: u32,
    ready: u32,
    task: u32,
    collisions: u32,
    /// Runs that drove at least one detour.
    detoured: u32,
    errors: u32,
    /// Sum of |lateral error| at the end over the runs that reached Ready, m.
    lateral_sum_m: f64,
    /// Sum of |yaw error| at the end over the runs that reached Ready, rad.
    yaw_sum_rad: f64,
    /// Sum of |stand-off error| at the end over the runs that reached Ready, m.
    stand_off_sum_m: f64,
    /// Runs that reached Ready within the manipulation tolerance ([`POSE_TOLERANCE`]).
    pose_ok: u32,
    /// Sum of the time to Ready over the runs that reached it, s.
    ready_time_sum_s: f64,
    safe_stops: u32,
    gated: u32,
    contact_losses: u32,
    /// Sum of the tracking RMS over the runs that manipulated, rad.
    tracking_sum_rad: f64,
    manipulated: u32,
}

impl Cell {
    fn add(&mut self, r: &MissionReport) {
        if !r.success {
            let why = if r.navigation_success {
                "task not done".to_owned()
            } else {
                r.safe_stops
                    .iter()
                    .rev()
                    .find(|s| s.terminal)
                    .map_or("no Ready".to_owned(), |s| s.reason.to_string())
            };
            *self.failures.entry(why).or_default() += 1;
        }
        self.ready += u32::from(r.navigation_success);
        self.task += u32::from(r.success);
        self.collisions += u32::from(r.base_collisions.unwrap_or(0) > 0);
        self.detoured += u32::from(!r.detours.is_empty());
        if r.navigation_success {
            if let Some(e) = r.final_pose_error {
                self.lateral_sum_m += e.lateral_error_m.abs();
                self.yaw_sum_rad += e.yaw_error_rad.abs();
                self.stand_off_sum_m += e.stand_off_error_m.abs();
                let (lateral, yaw, stand_off) = POSE_TOLERANCE;
                self.pose_ok += u32::from(
                    e.lateral_error_m.abs() <= lateral
                        && e.yaw_error_rad.abs() <= yaw
                        && e.stand_off_error_m.abs() <= stand_off,
                );
            }
            self.ready_time_sum_s += r.time_to_ready_s.unwrap_or(0.0);
        }
        self.safe_stops += u32::try_from(r.safe_stops.len()).unwrap_or(u32::MAX);
        self.gated += r.perception.gated;
        if let Some(m) = &r.manipulation {
            self.contact_losses += m.contact_losses;
            self.tracking_sum_rad += m.tracking_rms_rad;
            self.manipulated += 1;
        }
    }

    fn merge(&mut self, o: &Cell) {
        for (k, n) in &o.failures {
            *self.failures.entry(k.clone()).or_default() += n;
        }
        self.runs += o.runs;
        self.ready += o.ready;
        self.task += o.task;
        self.collisions += o.collisions;
        self.detoured += o.detoured;
        self.errors += o.errors;
        self.lateral_sum_m += o.lateral_sum_m;
        self.yaw_sum_rad += o.yaw_sum_rad;
        self.stand_off_sum_m += o.stand_off_sum_m;
        self.pose_ok += o.pose_ok;
        self.ready_time_sum_s += o.ready_time_sum_s;
        self.safe_stops += o.safe_stops;
        self.gated += o.gated;
        self.contact_losses += o.contact_losses;
        self.tracking_sum_rad += o.tracking_sum_rad;
        self.manipulated += o.manipulated;
    }
}

fn pct(k: u32, n: u32) -> f64 {
    100.0 * f64::from(k) / f64::from(n.max(1))
}

fn mean(sum: f64, n: u32) -> String {
    if n == 0 {
        "-".to_owned()
    } else {
        format!("{:.3}", sum / f64::from(n))
    }
}

/// `--condition`: which ablation conditions `--ablate` runs.
pub(crate) fn condition_arg() -> Arg {
    Arg::new("condition")
        .long("condition")
        .value_parser(clap::builder::PossibleValuesParser::new(
            ["hard", "all"]
                .into_iter()
                .chain(AblationCondition::ALL.map(AblationCondition::name)),
        ))
        .default_value("hard")
        .help(
            "Ablation conditions: hard = latency, obstacle and contact (each with the \
             variants it separates); all = nominal (every variant on the unchanged \
             scenarios), off_normal and detour too",
        )
}

/// `--perturb`: one condition's perturbation for a plain `tonav sim` run.
pub(crate) fn perturb_arg() -> Arg {
    Arg::new("perturb")
        .long("perturb")
        .value_name("CONDITION")
        .value_parser(AblationCondition::ALL.map(AblationCondition::name))
        .conflicts_with("ablate")
        .help(
            "Run under this --ablate condition (its perturbation of the scenario, drawn \
             from --seed, and its configuration changes): one ablation run, with the log",
        )
}

/// The condition `--perturb` names.
pub(crate) fn perturbation(m: &ArgMatches) -> Option<AblationCondition> {
    m.get_one::<String>("perturb")
        .and_then(|n| AblationCondition::from_name(n))
}

/// The conditions `--condition` names.
pub(crate) fn conditions(m: &ArgMatches) -> Vec<AblationCondition> {
    use AblationCondition as C;
    match m
        .get_one::<String>("condition")
        .map_or("hard", String::as_str)
    {
        "all" => C::ALL.to_vec(),
        "hard" => vec![C::Latency, C::Obstacle, C::Contact],
        name => C::from_name(name).into_iter().collect(),
    }
}

/// The (condition, variant) rows that are run.
fn rows(conditions: &[AblationCondition]) -> Vec<(AblationCondition, AblationVariant)> {
    conditions
        .iter()
        .flat_map(|c| c.variants().iter().map(move |v| (*c, *v)))
        .collect()
}

/// Runs every (condition, variant, task, seed) on `threads` threads and prints the
/// tables. Ctrl-C (`interrupt`) stops the runs in flight at their next tick and starts
/// no more; the tables then hold the runs finished before it, and `false` is returned.
pub(crate) fn ablate(
    base: &MissionConfig,
    scenarios: &[Scenario],
    conditions: &[AblationCondition],
    seeds: u64,
    threads: usize,
    interrupt: &AtomicBool,
) -> bool {
    let rows = rows(conditions);
    let jobs: Vec<(usize, usize, u64)> = (0..rows.len())
        .flat_map(|r| (0..scenarios.len()).flat_map(move |t| (1..=seeds).map(move |s| (r, t, s))))
        .collect();
    let cells = Mutex::new(vec![vec![Cell::default(); scenarios.len()]; rows.len()]);
    let next = Mutex::new(0usize);
    println!(
        "ablation: {} (condition, variant) rows x {} tasks x {seeds} seeds = {} runs on {threads} threads",
        rows.len(),
        scenarios.len(),
        jobs.len()
    );
    for c in conditions {
        println!("  condition {:<9} {}", c.name(), c.description());
    }
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                loop {
                    let job = {
                        let Ok(mut n) = next.lock() else { return };
                        let j = jobs.get(*n).copied();
                        *n += 1;
                        j
                    };
                    let Some((r, t, seed)) = job else { return };
                    if interrupt.load(Ordering::Relaxed) {
                        return;
                    }
                    let (condition, variant) = rows[r];
                    let result = run_cell(&scenarios[t], base, condition, variant, seed, interrupt);
                    if interrupt.load(Ordering::Relaxed) {
                        // Cut short: not a result of the condition.
                        return;
                    }
                    let Ok(mut cells) = cells.lock() else { return };
                    let c = &mut cells[r][t];
                    c.runs += 1;
                    match result {
                        Ok(run) => c.add(&run.report),
                        Err(e) => {
                            eprintln!(
                                "{} / {} / {} seed {seed}: {e}",
                                condition.name(),
                                variant.name(),
                                scenarios[t].name
                            );
                            c.errors += 1;
                        }
                    }
                }
            });
        }
    });
    let cells = cells.into_inner().unwrap_or_default();
    let names: Vec<String> = scenarios.iter().map(|s| s.name.clone()).collect();
    type Pick = fn(&Cell) -> String;
    let tables: [(&str, Pick); 13] = [
        ("Table I (navigation SR): Ready reached", |c| {
            format!("{}/{}", c.ready, c.runs)
        }),
        ("Table II (task SR): mission success", |c| {
            format!("{}/{}", c.task, c.runs)
        }),
        ("runs with a base collision", |c| {
            format!("{}/{}", c.collisions, c.runs)
        }),
        ("runs that drove a detour", |c| {
            format!("{}/{}", c.detoured, c.runs)
        }),
        (
            "mean |lateral error| at the end of runs that reached Ready, m",
            |c| mean(c.lateral_sum_m, c.ready),
        ),
        (
            "mean |yaw error| at the end of runs that reached Ready, deg",
            |c| mean(c.yaw_sum_rad.to_degrees(), c.ready),
        ),
        (
            "mean |stand-off error| at the end of runs that reached Ready, m",
            |c| mean(c.stand_off_sum_m, c.ready),
        ),
        (
            "Ready within |lateral| <= 2 cm, |yaw| <= 2 deg, |stand-off| <= 1.5 cm",
            |c| format!("{}/{}", c.pose_ok, c.runs),
        ),
        ("mean time to Ready, s", |c| {
            mean(c.ready_time_sum_s, c.ready)
        }),
        (
            "safe stops per run (all reasons, brief ones included)",
            |c| mean(f64::from(c.safe_stops), c.runs),
        ),
        ("observations rejected by the gate per run", |c| {
            mean(f64::from(c.gated), c.runs)
        }),
        ("contact losses per manipulated run", |c| {
            mean(f64::from(c.contact_losses), c.manipulated)
        }),
        ("joint tracking RMS per manipulated run, rad", |c| {
            mean(c.tracking_sum_rad, c.manipulated)
        }),
    ];
    for (title, pick) in tables {
        println!("\n{title}, {seeds} seeds per cell");
        print!("  {:<9} {:<36}", "condition", "variant");
        for n in &names {
            print!(" {n:>11}");
        }
        println!(" {:>11}", "overall");
        for (r, row) in cells.iter().enumerate() {
            let (condition, variant) = rows[r];
            print!("  {:<9} {:<36}", condition.name(), variant.name());
            let mut all = Cell::default();
            for c in row {
                print!(" {:>11}", pick(c));
                all.merge(c);
            }
            let overall = match title.split_once(':').map(|(t, _)| t) {
                Some("Table I (navigation SR)") => format!("{:.1}%", pct(all.ready, all.runs)),
                Some("Table II (task SR)") => format!("{:.1}%", pct(all.task, all.runs)),
                _ => pick(&all),
            };
            println!(" {overall:>11}");
        }
    }
    println!("\nwhy runs failed (all tasks), {seeds} seeds per cell");
    for (r, row) in cells.iter().enumerate() {
        let (condition, variant) = rows[r];
        let mut all = Cell::default();
        for c in row {
            all.merge(c);
        }
        let text: Vec<String> = all
            .failures
            .iter()
            .map(|(k, n)| format!("{k}: {n}"))
            .collect();
        println!(
            "  {:<9} {:<36} {}",
            condition.name(),
            variant.name(),
            if text.is_empty() {
                "-".to_owned()
            } else {
                text.join(", ")
            }
        );
    }
    let errors: u32 = cells.iter().flatten().map(|c| c.errors).sum();
    if errors > 0 {
        println!("\n{errors} runs ended in an error (counted as failures)");
    }
    if interrupt.load(Ordering::Relaxed) {
        let done: u32 = cells.iter().flatten().map(|c| c.runs).sum();
        println!(
            "\ninterrupted: the tables hold the {done} of {} runs finished before Ctrl-C",
            jobs.len()
        );
        return false;
    }
    true
}
