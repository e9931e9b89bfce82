//! Bad input: every bad graph is rejected by `hil check` and `hil run` with exit code 2 and
//! one sentence naming file:line:column, and nothing is started.

mod common;
use common::*;

/// A valid graph to start from; each case changes one thing.
const GOOD: &str = r#"Graph(
    rate_hz: 1000.0,
    deadline: 0.0008,
    mode: Lockstep,
    cycles: 10,
    nodes: {
        "rig": SimRig(params: "@ROOT@/params/rig_emulated_load.ron"),
        "drive": Stimulus(signal: Sine(amplitude: 1.0, freq_hz: 2.0)),
        "emulator": LoadModel(rig: "@ROOT@/params/rig_emulated_load.ron", load: "@ROOT@/loads/fan.ron"),
        "recorder": Recorder(path: "trace.csv"),
    },
    connections: [
        (from: "drive.out", to: "rig.u1"),
        (from: "rig.sensors", to: "emulator.sensors"),
        (from: "emulator.cmd", to: "rig.i2"),
    ],
    record: (ports: ["rig.sensors"], columns: {"Vdmf": "rig.sensors.omega1"}),
)
"#;

struct Case {
    name: &'static str,
    from: &'static str,
    to: &'static str,
    /// Expected "line:column" in the graph file.
    at: &'static str,
    /// Words the message must contain.
    says: &'static str,
}

const CASES: &[Case] = &[
    Case {
        name: "syntax",
        from: "    mode: Lockstep,\n",
        to: "    mode: Lockstep\n",
        at: "5:5",
        says: "",
    },
    Case {
        name: "unknown_key",
        from: "    cycles: 10,",
        to: "    cycles: 10,\n    speed: 3.0,",
        at: "6:5",
        says: "unknown field `speed`",
    },
    Case {
        name: "unknown_kind",
        from: "Recorder(path",
        to: "Logger(path",
        at: "10:21",
        says: "Logger",
    },
    Case {
        name: "unknown_port",
        from: "to: \"rig.u1\"",
        to: "to: \"rig.torque\"",
        at: "13:33",
        says: "has no input `torque`",
    },
    Case {
        name: "unknown_node",
        from: "from: \"drive.out\"",
        to: "from: \"motor.out\"",
        at: "13:16",
        says: "no node `motor`",
    },
    Case {
        name: "deadline_too_long",
        from: "deadline: 0.0008",
        to: "deadline: 0.002",
        at: "3:5",
        says: "not longer than the period",
    },
    Case {
        name: "negative_rate",
        from: "rate_hz: 1000.0",
        to: "rate_hz: -5.0",
        at: "2:5",
        says: "rate_hz",
    },
    Case {
        name: "missing_file",
        from: "@ROOT@/loads/fan.ron",
        to: "@ROOT@/loads/no_such_fan.ron",
        // The column depends on where the repository is: at the opening quote of the path.
        at: "9:quote",
        says: "does not exist",
    },
    Case {
        name: "twice_connected",
        from: "(from: \"emulator.cmd\", to: \"rig.i2\"),",
        to: "(from: \"emulator.cmd\", to: \"rig.i2\"),\n        (from: \"drive.out\", to: \"rig.i2\"),",
        at: "16:33",
        says: "connected twice",
    },
    Case {
        name: "record_unknown_port",
        from: "ports: [\"rig.sensors\"]",
        to: "ports: [\"rig.sensor\"]",
        at: "17:22",
        says: "not an output",
    },
    Case {
        name: "column_unknown_signal",
        from: "rig.sensors.omega1",
        to: "rig.sensors.omega9",
        at: "17:56",
        says: "not a signal",
    },
    Case {
        name: "missing_field",
        from: "    rate_hz: 1000.0,\n",
        to: "",
        at: "17:1",
        says: "rate_hz",
    },
    Case {
        name: "bad_node_name",
        from: "\"drive\": Stimulus",
        to: "\"Drive-1\": Stimulus",
        at: "8:9",
        says: "node name",
    },
    Case {
        name: "exec_not_found",
        from: "\"recorder\": Recorder(path: \"trace.csv\"),",
        to: "\"recorder\": Recorder(path: \"trace.csv\"),\n        \"user\": Exec(program: \"no_such_program_x\"),",
        at: "11:31",
        says: "not found",
    },
    Case {
        name: "signal_mismatch",
        from: "    },\n    connections: [\n",
        to: "        \"g\": Exec(program: \"gain_node\", inputs: {\"in\": [\"omega9\"]}, outputs: {\"out\": [\"y\"]}),\n    },\n    connections: [\n        (from: \"rig.sensors\", to: \"g.in\"),\n",
        at: "14:35",
        says: "needs signal `omega9`",
    },
    Case {
        name: "duplicate_node",
        from: "\"drive\": Stimulus",
        to: "\"rig\": Stimulus",
        at: "8:9",
        says: "duplicate key `rig` (first written at line 7, column 9)",
    },
    Case {
        name: "duplicate_field",
        from: "cycles: 10,",
        to: "cycles: 10,\n    cycles: 20,",
        at: "6:5",
        says: "duplicate key `cycles`",
    },
    Case {
        name: "loop_without_delay",
        from: "    },\n    connections: [\n",
        to: "        \"a\": Exec(program: \"gain_node\", inputs: {\"in\": [\"y\"]}, outputs: {\"out\": [\"y\"]}),\n        \"b\": Exec(program: \"gain_node\", inputs: {\"in\": [\"y\"]}, outputs: {\"out\": [\"y\"]}),\n    },\n    connections: [\n        (from: \"a.out\", to: \"b.in\"),\n        (from: \"b.out\", to: \"a.in\"),\n",
        at: "16:29",
        says: "loop without delay",
    },
];

#[test]
fn good_graph_passes_check() {
    let dir = scratch("good");
    let g = write_graph(&dir, "good.ron", GOOD);
    let o = run(&["check", g.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for g in ["graphs/quickstart.ron", "graphs/user_node.ron"] {
        let o = run(&["check", g]);
        assert!(o.status.success(), "{g}: {}", stderr(&o));
    }
}

#[test]
fn bad_graphs_exit_2_with_position_and_start_nothing() {
    let dir = scratch("bad");
    let mut failures = Vec::new();
    for c in CASES {
        assert!(
            GOOD.contains(c.from),
            "case {}: pattern not in the good graph",
            c.name
        );
        let text = GOOD.replacen(c.from, c.to, 1);
        let g = write_graph(&dir, &format!("{}.ron", c.name), &text);
        let gs = g.to_str().unwrap();
        for cmd in ["check", "run"] {
            let inst = instance(c.name);
            let o = if cmd == "check" {
                run(&["check", gs])
            } else {
                run(&["run", gs, "--instance", &inst])
            };
            let err = stderr(&o);
            let at = match c.at.strip_suffix(":quote") {
                Some(line) => {
                    let text = std::fs::read_to_string(&g).unwrap();
                    let l: usize = line.parse().unwrap();
                    let row = text.lines().nth(l - 1).unwrap();
                    let lit = c.to.replace("@ROOT@", &root().display().to_string());
                    let col = row[..row.find(&lit).unwrap()].chars().count();
                    format!("{l}:{col}")
                }
                None => c.at.to_string(),
            };
            let want = format!("{gs}:{at}: ");
            let ok = o.status.code() == Some(2)
                && err.starts_with(&format!("error: {want}"))
                && err.contains(c.says)
                && err.trim_end().lines().count() == 1;
            if !ok {
                failures.push(format!(
                    "{} ({cmd}): exit {:?}, stderr: {err}",
                    c.name,
                    o.status.code()
                ));
            }
            assert!(!dir.join("trace.csv").exists(), "{}: a run started", c.name);
            assert_clean(&inst);
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases wrong:\n{}",
        failures.len(),
        CASES.len(),
        failures.join("\n")
    );
}

#[test]
fn bad_parameter_file_is_named_with_position() {
    let dir = scratch("badparam");
    std::fs::write(
        dir.join("motor.ron"),
        std::fs::read_to_string(root().join("params/pittman_9232.ron"))
            .unwrap()
            .replace("j: 3.2e-6", "j: -3.2e-6"),
    )
    .unwrap();
    let rig = std::fs::read_to_string(root().join("params/rig_emulated_load.ron"))
        .unwrap()
        .replace("\"pittman_9232.ron\"", "\"motor.ron\"")
        .replace("\"pa228.ron\"", "\"@ROOT@/params/pa228.ron\"")
        .replace(
            "\"shaft_steel_8mm.ron\"",
            "\"@ROOT@/params/shaft_steel_8mm.ron\"",
        )
        .replace(
            "\"pittman_9232_load.ron\"",
            "\"@ROOT@/params/pittman_9232_load.ron\"",
        )
        .replace(
            "\"encoder_500cpr.ron\"",
            "\"@ROOT@/params/encoder_500cpr.ron\"",
        );
    write_graph(&dir, "rig.ron", &rig);
    let g = write_graph(
        &dir,
        "g.ron",
        &GOOD.replacen("@ROOT@/params/rig_emulated_load.ron", "rig.ron", 1),
    );
    let o = run(&["check", g.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    let motor = dir.join("motor.ron");
    assert!(
        err.starts_with(&format!("error: {}:", motor.display())),
        "names the motor file: {err}"
    );
    assert!(
        err.contains("`j`") || err.contains(".j"),
        "names the field: {err}"
    );
}

#[test]
fn bad_arguments_exit_2() {
    for args in [
        &["run"][..],
        &["run", "graphs/quickstart.ron", "--mode", "fast"],
        &["run", "graphs/quickstart.ron", "--cycles", "ten"],
        &["run", "graphs/quickstart.ron", "--instance", "no/slash"],
        &["run", "graphs/quickstart.ron", "--duration", "-1"],
        &["frobnicate"],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
}
