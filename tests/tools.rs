//! The analysis tools (`hil compare`, `hil impedance`, `hil plot`) end to end on traces of
//! the paper's graphs (issue 12): units from the trace's sidecar on every axis, table and
//! JSON; the multisine's lines found without `--freqs` (and a chirp refused); constant
//! columns explained; delays to the sample; legends off the data, no `-0` ticks; a file
//! that is not a trace called so.

mod common;
use common::*;
use std::path::{Path, PathBuf};

/// Runs `graph` in lockstep under its own instance into `dir`; returns the trace path.
fn lockstep(graph: &str, dir: &Path) -> PathBuf {
    let tag = Path::new(graph).file_stem().unwrap().to_str().unwrap();
    let inst = instance(tag);
    let trace = dir.join(format!("{tag}.csv"));
    let o = run(&[
        "run",
        graph,
        "--mode",
        "lockstep",
        "--instance",
        &inst,
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{graph}: {}", stderr(&o));
    assert_clean(&inst);
    trace
}

/// The `freqs_hz` list of the multisine in `graph` (Hz).
fn multisine_freqs(graph: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(root().join(graph)).unwrap();
    let start = text.find("freqs_hz: [").expect("a multisine") + "freqs_hz: [".len();
    let end = start + text[start..].find(']').unwrap();
    text[start..end]
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Texts of the `<text>` elements of an SVG file.
fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).unwrap();
    svg.split("<text")
        .skip(1)
        .filter_map(|s| {
            let body = &s[s.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

/// Tick labels that a person reads as "minus zero".
fn negative_zero(texts: &[String]) -> Vec<&String> {
    texts
        .iter()
        .filter(|t| {
            t.trim_start_matches('-') != t.as_str() && t[1..].chars().all(|c| c == '0' || c == '.')
        })
        .collect()
}

#[test]
fn tools_on_the_paper_traces() {
    let dir = scratch("tools");
    let graphs = [
        "graphs/paper_impedance.ron",
        "graphs/paper_real_load.ron",
        "graphs/paper_emulated_load.ron",
    ];
    let traces: Vec<PathBuf> = std::thread::scope(|s| {
        let hs: Vec<_> = graphs
            .iter()
            .map(|g| s.spawn(|| lockstep(g, &dir)))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let (imp, real, emulated) = (&traces[0], &traces[1], &traces[2]);
    let s = |p: &Path| p.to_str().unwrap().to_string();

    // impedance, good: without --freqs it finds exactly the graph's lines and reports the
    // bandwidth it reports with them.
    let imp_args = |extra: &[&str], out: &str| -> Vec<String> {
        let mut a: Vec<String> = [
            "impedance",
            &s(imp),
            "--j1",
            "3.2e-6",
            "--b1",
            "2.3e-6",
            "--jl",
            "2e-6",
            "--bl",
            "1e-6",
            "--skip",
            "1",
            "--json",
        ]
        .map(String::from)
        .to_vec();
        a.push(s(&dir.join(out)));
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let svg = dir.join("bode.svg");
    let o = run_owned(&imp_args(&["--plot", &s(&svg)], "found.json"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("found in `td`: 8 lines"),
        "{}",
        stdout(&o)
    );
    let found = json(&dir.join("found.json"));
    let want = multisine_freqs(graphs[0]);
    let got: Vec<f64> = found["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["freq_hz"].as_f64().unwrap())
        .collect();
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for (g, w) in got.iter().zip(&want) {
        assert!((g / w - 1.0).abs() < 1e-5, "found {g} Hz for {w} Hz");
    }
    let freqs = want
        .iter()
        .map(|f| f.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let o = run_owned(&imp_args(&["--freqs", &freqs], "given.json"));
    assert!(o.status.success(), "{}", stderr(&o));
    let given = json(&dir.join("given.json"));
    let bw = |v: &serde_json::Value| v["fidelity"]["bandwidth_hz"].as_f64().unwrap();
    assert!(
        (bw(&found) / bw(&given) - 1.0).abs() < 1e-6,
        "{} vs {}",
        bw(&found),
        bw(&given)
    );
    // The Bode plot: one legend (not one per panel), no "-0" tick.
    let texts = svg_texts(&svg);
    let legend = texts
        .iter()
        .filter(|t| t.starts_with("emulated, within"))
        .count();
    assert_eq!(legend, 1, "{texts:?}");
    assert!(
        negative_zero(&texts).is_empty(),
        "{:?}",
        negative_zero(&texts)
    );

    // impedance, bad: the chirp of the real-load run has no multisine: exit 2, says --freqs.
    let mut chirp = imp_args(&[], "chirp.json");
    chirp[1] = s(real);
    let o = run_owned(&chirp);
    assert_eq!(o.status.code(), Some(2), "{}", stdout(&o));
    assert!(
        stderr(&o).contains("no multisine excitation"),
        "{}",
        stderr(&o)
    );
    assert!(stderr(&o).contains("--freqs"), "{}", stderr(&o));

    // compare: units, constant columns explained, delays to the sample.
    let (cmp_json, cmp_svg) = (dir.join("cmp.json"), dir.join("cmp.svg"));
    let o = run(&[
        "compare",
        &s(real),
        &s(emulated),
        "--json",
        &s(&cmp_json),
        "--plot",
        &s(&cmp_svg),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = stdout(&o);
    assert!(!table.contains("NaN"), "{table}");
    for name in ["td", "t1", "td_tq", "t1_tq", "pdm", "Vdmf"] {
        let line = table
            .lines()
            .find(|l| l.starts_with(&format!("{name} ")))
            .unwrap();
        let delay = line.split_whitespace().last().unwrap();
        assert!(
            delay == "—" || (delay.len() <= 6 && !delay.contains('e')),
            "{line}"
        );
    }
    assert!(table.contains("t1: constant (0 A) in A"), "{table}");
    let row = |name: &str| {
        table
            .lines()
            .find(|l| l.starts_with(&format!("{name} ")))
            .unwrap()
            .to_string()
    };
    assert!(row("Vdmf").contains("rad/s"), "{table}");
    assert!(row("td").contains(" V "), "{table}");
    let v = json(&cmp_json);
    let sig = |name: &str| {
        v["signals"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["name"] == name)
            .unwrap()
            .clone()
    };
    assert_eq!(sig("Vdmf")["unit"], "rad/s");
    assert_eq!(sig("td")["unit"], "V");
    assert_eq!(sig("td")["delay_s"].as_f64(), Some(0.0));
    assert!(sig("t1")["rms_error_pct"].is_null() && sig("t1")["note"].is_string());
    // The compare plot: one legend, an error panel per signal with its unit.
    let texts = svg_texts(&cmp_svg);
    assert_eq!(
        texts.iter().filter(|t| *t == "emulated (B)").count(),
        1,
        "{texts:?}"
    );
    assert!(texts.iter().any(|t| t == "B − A (rad/s)"), "{texts:?}");
    assert!(texts.iter().any(|t| t == "td (V)"), "{texts:?}");
    assert!(
        negative_zero(&texts).is_empty(),
        "{:?}",
        negative_zero(&texts)
    );

    // plot: a signal chosen with -s keeps its unit.
    let plot_svg = dir.join("plot.svg");
    let o = run(&[
        "plot",
        &s(emulated),
        "-s",
        "rig.sensors.omega2",
        "-o",
        &s(&plot_svg),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let texts = svg_texts(&plot_svg);
    assert!(
        texts.iter().any(|t| t == "rig.sensors.omega2 (rad/s)"),
        "{texts:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_binary_file_is_not_called_a_parameter_file() {
    let dir = scratch("tools-garbage");
    let (bin, text) = (dir.join("garbage.csv"), dir.join("ok.csv"));
    std::fs::write(&bin, b"\x7fELF\x02\x01\x01\x00\x00\x00\xff\xfe").unwrap();
    std::fs::write(&text, "cycle,t,Vdmf\n0,0,1\n1,0.001,2\n2,0.002,3\n").unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // Bad: the binary file, as either trace of compare and as the trace of plot.
    for args in [
        vec!["compare".to_string(), s(&text), s(&bin)],
        vec!["plot".to_string(), s(&bin)],
    ] {
        let o = run_owned(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = stderr(&o);
        assert!(e.contains(&format!("{}:1:", s(&bin))), "{e}");
        assert!(
            e.contains("not a trace") && e.contains("header row of column names"),
            "{e}"
        );
        assert!(!e.contains("parameter"), "{e}");
    }
    // Good: the text trace.
    let o = run(&["compare", &s(&text), &s(&text), "-s", "Vdmf"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("Vdmf"), "{}", stdout(&o));
    let _ = std::fs::remove_dir_all(&dir);
}
