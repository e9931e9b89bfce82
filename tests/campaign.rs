//! `hil campaign`: candidates scored like plain runs, shards merged, refusals and failed
//! constraints reported, bad campaign files refused before anything runs, and a realtime
//! campaign on the simulated rig.

mod common;

use common::*;
use std::path::{Path, PathBuf};

/// A campaign file in `dir` (`@ROOT@` is the repository root).
fn campaign(dir: &Path, name: &str, body: &str) -> PathBuf {
    write_graph(dir, name, body)
}

/// The five candidates of the issue, 0.5 s each.
const FIVE: &str = r#"Campaign(
    graph: "@ROOT@/graphs/quickstart.ron",
    node: "emulator",
    candidates: {
        "fan": "@ROOT@/loads/fan.ron",
        "parker rotor": "@ROOT@/loads/parker_rotor.ron",
    },
    sweeps: [(name: "disc", base: "@ROOT@/loads/parker_rotor.ron", param: "j", values: [1e-6, 2e-6, 4e-6])],
    segment: 0.5,
    settle: 0.2,
    criteria: {
        "i1_rms": Rms("rig.sensors.i1"),
        "i1_peak": PeakAbs("rig.sensors.i1"),
        "w1_mean": Mean("rig.sensors.omega1"),
        "energy": Energy(torque: "rig.sensors.torque1", speed: "rig.sensors.omega1"),
        "trips": LimitTrips,
    },
    constraints: [(criterion: "i1_peak", max: 1.5)],
    rank_by: "i1_rms",
)
"#;

fn summary_of(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn row<'a>(s: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    s["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == name)
        .unwrap_or_else(|| panic!("no row {name} in {s}"))
}

fn crit(r: &serde_json::Value, c: &str) -> f64 {
    r["criteria"][c]
        .as_f64()
        .unwrap_or_else(|| panic!("{c} of {r}"))
}

fn campaign_run(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "campaign".to_string(),
        file.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    run_owned(&args)
}

fn close(a: f64, b: f64, rel: f64, what: &str) {
    assert!(
        (a - b).abs() <= rel * b.abs().max(1e-300),
        "{what}: {a} vs {b} (relative {rel})"
    );
}

#[test]
fn criteria_equal_those_of_plain_lockstep_runs_with_each_load() {
    let dir = scratch("camp-eq");
    let file = campaign(&dir, "five.ron", FIVE);
    let out = dir.join("out");
    let o = campaign_run(&file, &out, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("rank") && text.contains("disc j=4e-6"),
        "{text}"
    );
    let s = summary_of(&out);
    assert_eq!(s["rows"].as_array().unwrap().len(), 5);
    for f in ["summary.csv", "report.html", "overlays.png", "fan.csv"] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("disc j=2e-6"),
        "inline plots"
    );
    // Each candidate's load, written by the test, in a plain graph run with the processes.
    let quick = std::fs::read_to_string(root().join("graphs/quickstart.ron"))
        .unwrap()
        .replace("\"../", "\"@ROOT@/");
    let loads = [
        ("fan", "@ROOT@/loads/fan.ron".to_string()),
        ("parker rotor", "@ROOT@/loads/parker_rotor.ron".to_string()),
        ("disc j=1e-6", "Inertia(j: 1e-6, b: 1.0e-6)".to_string()),
        ("disc j=2e-6", "Inertia(j: 2e-6, b: 1.0e-6)".to_string()),
        ("disc j=4e-6", "Inertia(j: 4e-6, b: 1.0e-6)".to_string()),
    ];
    for (k, (name, load)) in loads.iter().enumerate() {
        let load_file = if load.starts_with("Inertia") {
            let p = dir.join(format!("disc{k}.ron"));
            std::fs::write(&p, load).unwrap();
            p.display().to_string()
        } else {
            load.clone()
        };
        let g = write_graph(
            &dir,
            &format!("g{k}.ron"),
            &quick.replace("@ROOT@/loads/fan.ron", &load_file),
        );
        let trace = dir.join(format!("plain{k}.csv"));
        let inst = instance("camp-eq");
        let o = run_owned(&[
            "run".into(),
            g.display().to_string(),
            "--mode".into(),
            "lockstep".into(),
            "--cycles".into(),
            "500".into(),
            "--instance".into(),
            inst.clone(),
            "--trace".into(),
            trace.display().to_string(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_clean(&inst);
        let t = Trace::read(&trace);
        let i1 = t.values("rig.sensors.i1");
        let w1 = t.values("rig.sensors.omega1");
        let tq = t.values("rig.sensors.torque1");
        assert_eq!(i1.len(), 500);
        let rms = (i1.iter().map(|v| v * v).sum::<f64>() / 500.0).sqrt();
        let peak = i1.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mean = w1.iter().sum::<f64>() / 500.0;
        let energy = tq.iter().zip(&w1).map(|(a, b)| a * b).sum::<f64>() * 1e-3;
        let r = row(&s, name);
        assert_eq!(r["status"], "ok", "{r}");
        close(crit(r, "i1_rms"), rms, 1e-12, &format!("{name} i1_rms"));
        close(crit(r, "i1_peak"), peak, 1e-12, &format!("{name} i1_peak"));
        close(crit(r, "w1_mean"), mean, 1e-12, &format!("{name} w1_mean"));
        close(crit(r, "energy"), energy, 1e-12, &format!("{name} energy"));
        // The rig's default overspeed limit (a Warn) may trip: counted as the plain run's.
        let trips = t.values("flags.limit").iter().sum::<f64>();
        assert_eq!(crit(r, "trips"), trips);
    }
    // Ranked by i1_rms, smallest first.
    let mut ranked: Vec<(u64, f64)> = s["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["rank"].as_u64().unwrap(), crit(r, "i1_rms")))
        .collect();
    ranked.sort_by_key(|x| x.0);
    assert!(ranked.windows(2).all(|w| w[0].1 <= w[1].1), "{ranked:?}");
}

/// What must agree between summaries: everything but paths and the shard label.
fn essence(s: &serde_json::Value) -> Vec<serde_json::Value> {
    s["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            serde_json::json!({
                "name": r["name"], "status": r["status"], "criteria": r["criteria"],
                "constraints": r["constraints"], "pass": r["pass"], "rank": r["rank"],
                "window": r["window"],
            })
        })
        .collect()
}

#[test]
fn shards_merged_equal_the_whole_campaign() {
    let dir = scratch("camp-shard");
    let file = campaign(&dir, "five.ron", FIVE);
    let whole = dir.join("whole");
    let o = campaign_run(&file, &whole, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut parts = Vec::new();
    for i in 0..2 {
        let d = dir.join(format!("s{i}"));
        let o = campaign_run(&file, &d, &["--shard", &format!("{i}/2")]);
        assert!(o.status.success(), "{}", stderr(&o));
        let s = summary_of(&d);
        assert_eq!(s["shard"], format!("{i}/2"));
        let n = s["rows"].as_array().unwrap().len();
        assert_eq!(n, if i == 0 { 3 } else { 2 }, "every second candidate");
        parts.push(d);
    }
    let merged = dir.join("merged");
    let o = run_owned(&[
        "campaign".into(),
        "merge".into(),
        parts[0].display().to_string(),
        parts[1].display().to_string(),
        "--out".into(),
        merged.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = summary_of(&merged);
    assert_eq!(essence(&m), essence(&summary_of(&whole)));
    assert!(merged.join("report.html").is_file() && merged.join("overlays.png").is_file());
    // The same shard twice is refused.
    let o = run_owned(&[
        "campaign".into(),
        "merge".into(),
        parts[0].display().to_string(),
        parts[0].display().to_string(),
        "--out".into(),
        dir.join("bad").display().to_string(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn a_bad_candidate_is_refused_with_its_reason_and_the_others_run() {
    let dir = scratch("camp-bad");
    std::fs::write(dir.join("negative.ron"), "Inertia(j: -1e-6, b: 1e-6)").unwrap();
    let body = format!(
        r#"Campaign(
    graph: "@ROOT@/graphs/quickstart.ron",
    node: "emulator",
    candidates: {{ "fan": "@ROOT@/loads/fan.ron", "negative": "{}" }},
    sweeps: [(name: "disc", base: "@ROOT@/loads/parker_rotor.ron", param: "j", values: [-2e-6, 2e-6])],
    segment: 0.3,
    criteria: {{ "i1_rms": Rms("rig.sensors.i1") }},
    rank_by: Descending("i1_rms"),
)
"#,
        dir.join("negative.ron").display()
    );
    let file = campaign(&dir, "bad.ron", &body);
    let out = dir.join("out");
    let o = campaign_run(&file, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "some ran: exit 0; {}", stderr(&o));
    let s = summary_of(&out);
    for name in ["negative", "disc j=-2e-6"] {
        let r = row(&s, name);
        assert_eq!(r["status"], "refused", "{r}");
        let why = r["reason"].as_str().unwrap();
        assert!(why.contains('j') && why.contains("positive"), "{why}");
        assert!(r["rank"].is_null());
    }
    for name in ["fan", "disc j=2e-6"] {
        assert_eq!(row(&s, name)["status"], "ok");
    }
    // Descending: the larger i1_rms ranks first.
    let (fan, disc) = (row(&s, "fan"), row(&s, "disc j=2e-6"));
    let fan_first = crit(fan, "i1_rms") > crit(disc, "i1_rms");
    assert_eq!(fan["rank"].as_u64(), Some(if fan_first { 1 } else { 2 }));
    // Only bad candidates: exit 1, the report still written.
    let only = body
        .replace(r#""fan": "@ROOT@/loads/fan.ron", "#, "")
        .replace("-2e-6, 2e-6", "-2e-6");
    let file = campaign(&dir, "only_bad.ron", &only);
    let out2 = dir.join("out2");
    let o = campaign_run(&file, &out2, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(summary_of(&out2)["rows"].as_array().unwrap().len(), 2);
}

#[test]
fn a_constraint_fails_where_it_should() {
    let dir = scratch("camp-cons");
    // The fan turns slowly (~100 rad/s RMS), the rotor fast (~500): a bound of 300 rad/s
    // between them.
    let body = FIVE
        .replace(
            "constraints: [(criterion: \"i1_peak\", max: 1.5)]",
            "constraints: [(criterion: \"w1_mean\", max: 300.0), (criterion: \"i1_peak\", min: 0.1)]",
        )
        .replace("values: [1e-6, 2e-6, 4e-6]", "values: [4e-6]");
    let file = campaign(&dir, "cons.ron", &body);
    let out = dir.join("out");
    let o = campaign_run(&file, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary_of(&out);
    let fan = row(&s, "fan");
    assert!(crit(fan, "w1_mean") < 300.0);
    assert_eq!(fan["pass"], true, "{fan}");
    assert_eq!(
        fan["rank"], 1,
        "the only one meeting every constraint ranks first"
    );
    for name in ["parker rotor", "disc j=4e-6"] {
        let r = row(&s, name);
        assert!(crit(r, "w1_mean") > 300.0);
        assert_eq!(r["pass"], false);
        assert_eq!(r["constraints"][0]["pass"], false, "{r}");
        assert_eq!(r["constraints"][1]["pass"], true, "{r}");
        assert!(r["rank"].as_u64().unwrap() > 1);
    }
    // Although its i1_rms is the largest, the fan is first; the CSV says which failed.
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("1,fan,"), "{csv}");
    assert_eq!(csv.matches(",fail,").count(), 2, "{csv}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("class=\"fail\"") && html.contains("class=\"pass\""));
}

#[test]
fn bad_campaign_files_are_exit_2_at_file_line_column_before_anything_runs() {
    let dir = scratch("camp-input");
    let cases = [
        (
            "signal",
            FIVE.replace("Rms(\"rig.sensors.i1\")", "Rms(\"rig.sensors.i9\")"),
            "rig.sensors.i9",
            12,
        ),
        (
            "param",
            FIVE.replace("param: \"j\"", "param: \"k\""),
            "no parameter `k`",
            8,
        ),
        (
            "empty",
            FIVE.replace(
                r#""fan": "@ROOT@/loads/fan.ron",
        "parker rotor": "@ROOT@/loads/parker_rotor.ron","#,
                "",
            )
            .replace("values: [1e-6, 2e-6, 4e-6]", "values: []"),
            "no candidate",
            4,
        ),
        (
            "missing",
            FIVE.replace("loads/fan.ron", "loads/nofan.ron"),
            "does not exist",
            5,
        ),
        (
            "rank",
            FIVE.replace("rank_by: \"i1_rms\"", "rank_by: \"i2_rms\""),
            "rank_by names no criterion",
            19,
        ),
    ];
    for (tag, body, what, line) in cases {
        let file = campaign(&dir, &format!("{tag}.ron"), &body);
        let out = dir.join(format!("out-{tag}"));
        let o = campaign_run(&file, &out, &[]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{tag}: {err}");
        assert!(err.contains(what), "{tag}: {err}");
        let at = format!("{}:{line}:", file.display());
        assert!(err.contains(&at), "{tag}: {err} (expected {at})");
        assert_eq!(err.trim().lines().count(), 1, "{tag}: one sentence: {err}");
        assert!(!out.exists(), "{tag}: nothing written");
    }
}

/// Two candidates on the simulated rig in one realtime run: the fan (the graph's own load,
/// scored from cycle `settle`) and the Parker rotor (hot-swapped at K, scored from
/// K + settle). Each lockstep candidate is scored on the same cycle window of a run with
/// that load from cycle 0 (`--windows-of`): the stimulus (a chirp) is a function of the
/// cycle, so both see the same drive, and a second of settling lets the history before the
/// swap die out.
#[test]
fn a_realtime_campaign_on_the_sim_rig_agrees_with_lockstep() {
    let _lock = realtime_lock();
    let dir = scratch("camp-rt");
    let body = r#"Campaign(
    graph: "@ROOT@/graphs/quickstart.ron",
    node: "emulator",
    candidates: { "fan": "@ROOT@/loads/fan.ron", "parker rotor": "@ROOT@/loads/parker_rotor.ron" },
    segment: 2.0,
    settle: 1.0,
    criteria: {
        "i1_rms": Rms("rig.sensors.i1"),
        "w1_rms": Rms("rig.sensors.omega1"),
    },
    rank_by: "w1_rms",
)
"#;
    let file = campaign(&dir, "rt.ron", body);
    let rt = dir.join("rt");
    let o = campaign_run(&file, &rt, &["--mode", "realtime"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary_of(&rt);
    // The run is gone and left nothing behind.
    let err = stderr(&o);
    let inst = err
        .lines()
        .find_map(|l| l.strip_prefix("realtime run: instance "))
        .and_then(|r| r.split(',').next())
        .unwrap_or_else(|| panic!("the instance is named: {err}"));
    assert_clean(inst);
    let fan = row(&s, "fan");
    assert_eq!(fan["status"], "ok", "{fan}");
    assert_eq!(
        fan["window"],
        serde_json::json!([1000, 3000]),
        "the graph's own load"
    );
    let rotor = row(&s, "parker rotor");
    let lock = dir.join("lock");
    let o = campaign_run(&file, &lock, &["--windows-of", &rt.display().to_string()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let l = summary_of(&lock);
    // On the wall clock a cycle can miss its deadline (the rig then holds its last
    // command) or lose its row: such a window differs from lockstep by what that did, so
    // the 5 % agreement is held for the clean windows; a disturbed one must say so.
    let agree = |r: &serde_json::Value, name: &str| -> bool {
        let clean = r["disturbed"].as_u64().unwrap() == 0;
        for c in ["i1_rms", "w1_rms"] {
            let (a, b) = (crit(r, c), crit(row(&l, name), c));
            if clean {
                close(a, b, 0.05, &format!("{name} {c}"));
            } else {
                eprintln!(
                    "note: {name}: {} disturbed cycles in the window; {c} realtime {a} lockstep {b}",
                    r["disturbed"]
                );
            }
        }
        clean
    };
    assert_eq!(
        row(&l, "fan")["disturbed"],
        0,
        "lockstep is never disturbed"
    );
    let fan_clean = agree(fan, "fan");
    match rotor["status"].as_str().unwrap() {
        "ok" => {
            let w = rotor["window"].as_array().unwrap();
            assert!(
                w[0].as_u64().unwrap() >= 3000 + 1000,
                "after the fan's window and settle"
            );
            if agree(rotor, "parker rotor") && fan_clean {
                assert_eq!(essence_ranks(&s), essence_ranks(&l), "the same ranking");
            }
        }
        // The swap protocol refuses a new process that misses deadlines in its warm-up (a
        // loaded machine): reported with the protocol's reason, the campaign went on.
        "refused" => {
            let why = rotor["reason"].as_str().unwrap();
            assert!(why.contains("swap"), "{why}");
            eprintln!("note: the rotor's swap was refused on this machine: {why}");
        }
        other => panic!("rotor {other}: {rotor}"),
    }
}

fn essence_ranks(s: &serde_json::Value) -> Vec<(String, u64)> {
    let mut v: Vec<(String, u64)> = s["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["name"].as_str().unwrap().to_string(),
                r["rank"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    v.sort();
    v
}

/// Measurement (`--ignored`, prints, asserts nothing of the wall clock): a realtime
/// campaign of the fan and the Parker rotor against lockstep on the same windows — the
/// relative difference of each criterion and the disturbed cycles of each window.
#[test]
#[ignore]
fn measure_realtime_against_lockstep() {
    let _lock = realtime_lock();
    let dir = scratch("camp-rtm");
    let body = r#"Campaign(
    graph: "@ROOT@/graphs/quickstart.ron",
    node: "emulator",
    candidates: { "fan": "@ROOT@/loads/fan.ron", "parker rotor": "@ROOT@/loads/parker_rotor.ron" },
    segment: 2.0,
    settle: 1.0,
    criteria: { "i1_rms": Rms("rig.sensors.i1"), "w1_rms": Rms("rig.sensors.omega1") },
    rank_by: "w1_rms",
)
"#;
    let file = campaign(&dir, "rt.ron", body);
    let (rt, lock) = (dir.join("rt"), dir.join("lock"));
    let o = campaign_run(&file, &rt, &["--mode", "realtime"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = campaign_run(&file, &lock, &["--windows-of", &rt.display().to_string()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (s, l) = (summary_of(&rt), summary_of(&lock));
    for name in ["fan", "parker rotor"] {
        let r = row(&s, name);
        if r["status"] != "ok" {
            println!("{name}: {} ({})", r["status"], r["reason"]);
            continue;
        }
        for c in ["i1_rms", "w1_rms"] {
            let (a, b) = (crit(r, c), crit(row(&l, name), c));
            println!(
                "{name} {c}: realtime {a:.6} lockstep {b:.6} ({:+.2} %), window {}, disturbed cycles {}",
                (a - b) / b * 100.0,
                r["window"],
                r["disturbed"]
            );
        }
    }
}
