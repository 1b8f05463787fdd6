//! What dora adds on one machine: the latency of a 640×480 RGB frame, its depth frame
//! and a mask from one node to another (p50 / p99), against the same messages handed
//! over a channel inside one process (the baseline, run first); and the mission's
//! capture-to-fusion delay through the simulated dataflow against in process.
//!
//! ```text
//! TONAV_DORA=$(which dora) cargo bench -p tonav-dora --bench dataflow_latency
//! ```
//!
//! The bench runs itself as the two nodes of its dataflow (`--node sender|receiver`),
//! so it needs nothing but the dora CLI (`TONAV_DORA`, 1.1.0).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Duration;

use dora_node_api::dora_core::config::DataId;
use dora_node_api::futures::StreamExt;
use dora_node_api::{DoraArray, DoraNode, Event, IntoArrow, MetadataParameters, Parameter};
use tonav_core::{CameraIntrinsics, DepthImage, RgbImage, Timestamp};
use tonav_dora::contract::{self, MaskAnswer};
use tonav_dora::link::UnixClock;
use tonav_hw::{Clock, RgbdFrame};

/// Frames sent (each an image, a depth frame and a mask), at 30 Hz.
const MESSAGES: usize = 300;
const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const SENT_AT: &str = "bench_sent_ns";

/// One message of each kind, as the nodes send them.
fn messages(stamp: Timestamp) -> [(&'static str, DoraArray, MetadataParameters); 3] {
    let n = (WIDTH * HEIGHT) as usize;
    let rgb: Vec<u8> = (0..3 * n).map(|i| (i % 251) as u8).collect();
    let depth_m: Vec<f32> = (0..n).map(|i| 0.5 + (i % 1000) as f32 * 1e-3).collect();
    let frame = RgbdFrame {
        stamp,
        intrinsics: CameraIntrinsics::new(605.0, 605.0, 319.5, 239.5, WIDTH, HEIGHT).unwrap(),
        color: RgbImage::new(WIDTH, HEIGHT, &rgb).unwrap(),
        depth: DepthImage::from_metres(WIDTH, HEIGHT, &depth_m).unwrap(),
    };
    let (rgb, pi) = contract::encode_image(&frame);
    let (mm, pd) = contract::encode_depth(&frame);
    let (mask, pm) = contract::encode_masks(&MaskAnswer {
        captured_at: stamp,
        request: Some(1),
        size: (WIDTH, HEIGHT),
        mask: Some((0..n).map(|i| u8::from(i % 7 == 0)).collect()),
        latency_s: None,
        lost: false,
    });
    [
        (contract::ids::IMAGE, rgb.into_arrow(), pi),
        (contract::ids::DEPTH, mm.into_arrow(), pd),
        (contract::ids::MASKS, mask, pm),
    ]
}

fn now_ns() -> i64 {
    i64::try_from(UnixClock.now().as_nanos()).unwrap_or(i64::MAX)
}

fn sender() {
    let (mut node, mut events) = DoraNode::init_from_env().expect("init");
    let mut sent = 0;
    while let Some(event) = dora_node_api::futures::executor::block_on(events.next()) {
        match event {
            Event::Input { .. } if sent < MESSAGES => {
                for (id, data, mut p) in messages(UnixClock.now()) {
                    p.insert(SENT_AT.into(), Parameter::Integer(now_ns()));
                    node.send_output(DataId::from(id.to_owned()), p, data)
                        .expect("send");
                }
                sent += 1;
            }
            Event::Input { .. } => break,
            Event::Stop(_) => break,
            _ => {}
        }
    }
}

fn receiver(out: &Path) {
    let (_node, mut events) = DoraNode::init_from_env().expect("init");
    let mut latency: [Vec<f64>; 3] = Default::default();
    while let Some(event) = dora_node_api::futures::executor::block_on(events.next()) {
        let Event::Input { id, metadata, data } = event else {
            if matches!(event, Event::Stop(_)) {
                break;
            }
            continue;
        };
        let received = now_ns();
        let p = &metadata.parameters;
        let Some(Parameter::Integer(sent)) = p.get(SENT_AT) else {
            continue;
        };
        let k = match id.as_str() {
            contract::ids::IMAGE => {
                contract::decode_image(&data, p).expect("image");
                0
            }
            contract::ids::DEPTH => {
                contract::decode_depth(&data, p).expect("depth");
                1
            }
            _ => {
                contract::decode_masks(&data, p).expect("masks");
                2
            }
        };
        latency[k].push((received - sent) as f64 * 1e-3);
    }
    std::fs::write(out, serde_json::to_string(&latency).unwrap()).expect("write results");
}

fn percentiles(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// The baseline: the same messages from one thread to another over a channel (the
/// payloads are moved, as dora's shared memory hands them over without a copy).
fn in_process() -> [Vec<f64>; 3] {
    let (tx, rx) = std::sync::mpsc::channel::<(usize, DoraArray, i64)>();
    let consumer = std::thread::spawn(move || {
        let mut latency: [Vec<f64>; 3] = Default::default();
        while let Ok((k, _data, sent)) = rx.recv() {
            latency[k].push((now_ns() - sent) as f64 * 1e-3);
        }
        latency
    });
    for _ in 0..MESSAGES {
        for (k, (_, data, _)) in messages(UnixClock.now()).into_iter().enumerate() {
            tx.send((k, data, now_ns())).unwrap();
        }
        std::thread::sleep(Duration::from_millis(33));
    }
    drop(tx);
    consumer.join().unwrap()
}

fn dora() -> PathBuf {
    PathBuf::from(std::env::var_os("TONAV_DORA").unwrap_or_else(|| {
        eprintln!("dataflow_latency: set TONAV_DORA to the dora CLI 1.1.0 (bash dataflows/test.sh installs it)");
        std::process::exit(2)
    }))
}

fn dora_run(dir: &Path, yml: &str) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("dataflow.yml"), yml).unwrap();
    let out = Command::new(dora())
        .args(["run", "dataflow.yml", "--stop-after", "600s"])
        .current_dir(dir)
        .output()
        .expect("dora run");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn transport(dir: &Path) -> [Vec<f64>; 3] {
    let me = std::env::current_exe().unwrap();
    let results = dir.join("latency.json");
    let yml = format!(
        "nodes:
  - id: sender
    path: {me}
    args: --node sender
    inputs:
      tick: dora/timer/millis/33
    outputs: [image, depth, masks]
  - id: receiver
    path: {me}
    args: --node receiver {results}
    inputs:
      image: {{source: sender/image, queue_size: 100}}
      depth: {{source: sender/depth, queue_size: 100}}
      masks: {{source: sender/masks, queue_size: 100}}
",
        me = me.display(),
        results = results.display()
    );
    dora_run(dir, &yml);
    serde_json::from_str(&std::fs::read_to_string(results).unwrap()).unwrap()
}

/// The mission's mean capture-to-fusion delay, s: the drawer through the simulated
/// dataflow, and in process.
fn fusion_delay(dir: &Path) -> (f64, f64) {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .unwrap();
    let scenario = repo.join("tonav-sim/scenarios/drawer.toml");
    let s = scenario.display();
    let yml = format!(
        "nodes:
  - id: sim
    path: {sim}
    args: --scenario {s}
    inputs: {{advance: mission/advance, twist: mission/twist, joint_command: mission/joint_command}}
    outputs: [image, depth, instances, odometry, joint_state, sim_state]
  - id: segmenter
    path: {seg}
    args: --scenario {s}
    inputs: {{instances: sim/instances, mask_request: mission/mask_request}}
    outputs: [masks]
  - id: mission
    path: {mission}
    args: --sim --scenario {s} --report {report}
    inputs: {{image: sim/image, depth: sim/depth, odometry: sim/odometry, joint_state: sim/joint_state, sim_state: sim/sim_state, masks: segmenter/masks}}
    outputs: [advance, twist, joint_command, mask_request]
",
        sim = env!("CARGO_BIN_EXE_tonav-dora-sim"),
        seg = env!("CARGO_BIN_EXE_tonav-dora-sim-segmenter"),
        mission = env!("CARGO_BIN_EXE_tonav-dora-mission"),
        report = dir.join("report.json").display(),
    );
    dora_run(dir, &yml);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let through = report["perception"]["mean_delay_s"].as_f64().unwrap();
    let reference = tonav::mission::sim::run_scenario(
        &tonav_sim::Scenario::from_file(&scenario).unwrap(),
        &tonav::mission::MissionConfig::default(),
        &tonav::mission::sim::SimRunOptions::default(),
        &mut |_, _| {},
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap()
    .report;
    (through, reference.perception.mean_delay_s)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--node") {
        match args.get(i + 1).map(String::as_str) {
            Some("sender") => sender(),
            Some("receiver") => receiver(Path::new(&args[i + 2])),
            other => panic!("unknown node {other:?}"),
        }
        return ExitCode::SUCCESS;
    }
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dataflow-latency");
    let _ = std::fs::remove_dir_all(&dir);
    let mut baseline = in_process();
    let mut through = transport(&dir.join("transport"));
    println!(
        "{MESSAGES} messages of each kind at 30 Hz, {WIDTH}×{HEIGHT}, one machine (µs, send to receive)"
    );
    println!(
        "message            in process p50 / p99      through dora p50 / p99      ratio p50 / p99"
    );
    for (k, name) in ["rgb8 image", "mono16 depth", "mask (Boolean)"]
        .iter()
        .enumerate()
    {
        let (b50, b99) = percentiles(&mut baseline[k]);
        let (d50, d99) = percentiles(&mut through[k]);
        println!(
            "{name:<18} {b50:>10.1} / {b99:>8.1}      {d50:>10.1} / {d99:>8.1}      {:>7.1} / {:>7.1}",
            d50 / b50.max(1e-3),
            d99 / b99.max(1e-3)
        );
    }
    let (dataflow, process) = fusion_delay(&dir.join("mission"));
    println!(
        "drawer: mean capture-to-fusion delay {:.1} ms through the dataflow, {:.1} ms in process",
        dataflow * 1e3,
        process * 1e3
    );
    ExitCode::SUCCESS
}
