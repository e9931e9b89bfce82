//! `hil scope`: a live terminal scope of the signals of a running instance (ratatui), or a
//! snapshot of N cycles to CSV or PNG for scripts. The `hil` binary parses the command line
//! into [`Options`] and calls [`run`].
//!
//! The scope attaches as one more subscriber of the ports it shows and of the cycle reports
//! (`hil_runtime::probe::Watch`): it is never notified and never waited for, and the
//! subscriber buffers overwrite their oldest samples when it lags, so it cannot slow or
//! block the loop. Cycles are put together by cycle number, with the frame of the
//! generation the cycle report names (docs/scope.md has the usage). The signals and their
//! ports are chosen by `hil_runtime::probe::Signals`, as `hil ui` chooses them; a CSV
//! snapshot is written by the trace crate's CSV sink (`hil_trace::csv`), with its sidecar.

use hil_runtime::frame::CycleReport;
use hil_runtime::graph::Graph;
use hil_runtime::probe::{CycleRow, Probe, Signal, Signals, Watch};
use hil_runtime::swap::{Refused, running_graph};
use hil_tools::plot::{Panel, Series, decimate, draw_panels, sig};
use hil_trace::TraceSink;
use std::collections::VecDeque;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Cycles a late frame is waited for before the scope takes it as lost.
const LAG: u64 = 20;
/// Most cycles the live window keeps.
const MAX_WINDOW_CYCLES: f64 = 2e6;
/// How often the live view is redrawn.
const REDRAW: Duration = Duration::from_millis(100);
/// How often the subscriptions are read (the buffers hold 512 cycles).
const POLL: Duration = Duration::from_millis(5);

/// What `hil scope` is asked to do (its command line).
#[derive(Debug, Clone)]
pub struct Options {
    /// Signals to show: `node.port.signal` or a column name of the graph's `record`
    /// section (e.g. `Vdmf`).
    pub signals: Vec<String>,
    /// Instance name.
    pub instance: String,
    /// Width of the rolling plots, s of model time.
    pub window: f64,
    /// Record this many consecutive cycles without a terminal UI, write `out`, exit.
    pub snapshot: Option<u64>,
    /// The snapshot's file: `.csv` (columns cycle, t, the signals; with its sidecar) or
    /// `.png` (plots).
    pub out: Option<PathBuf>,
    /// Wait up to this long for the instance to start, s (0: it must be running).
    pub wait: f64,
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

/// Why `name` is not a signal of the running `graph`, with the valid names.
fn unknown(graph: &Graph, name: &str) -> String {
    format!(
        "unknown signal `{name}`: give `node.port.signal` or a column of the graph's record section; the running graph has {}",
        Signals::valid(graph).join(", ")
    )
}

/// The running graph of `instance`, waiting up to `wait` for it to start (and a moment
/// more for a run that has just taken its name to write its graph), or until `stop`.
fn graph_of(
    instance: &str,
    wait: Duration,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Graph, String> {
    let until = Instant::now() + wait;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(format!(
                "interrupted while waiting for instance `{instance}`"
            ));
        }
        match running_graph(instance) {
            Ok(g) => return Ok(g),
            Err(Refused::Run(m) | Refused::Input(m)) => {
                let now = Instant::now();
                let starting = hil_runtime::instance::is_running(instance)
                    && now < until + Duration::from_secs(2);
                if now >= until && !starting {
                    return Err(m);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Runs `hil scope`: the exit code (2 bad arguments, 1 no such instance or a failure, 130
/// interrupted during a snapshot).
pub fn run(a: &Options) -> ExitCode {
    if !(a.window.is_finite() && a.window > 0.0) {
        return fail(
            2,
            format!(
                "--window must be a positive number of seconds, got {}",
                a.window
            ),
        );
    }
    if !(a.wait.is_finite() && a.wait >= 0.0) {
        return fail(
            2,
            format!("--wait must be a number of seconds ≥ 0, got {}", a.wait),
        );
    }
    let ext = a.out.as_ref().map(|p| {
        p.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default()
    });
    if let (Some(out), Some(e)) = (&a.out, &ext)
        && e != "csv"
        && e != "png"
    {
        return fail(
            2,
            format!(
                "--out {}: end the file name with .csv or .png",
                out.display()
            ),
        );
    }
    if a.snapshot.is_none() && !std::io::stdout().is_terminal() {
        return fail(
            2,
            "the live scope needs a terminal; record cycles with --snapshot N --out FILE.csv|.png",
        );
    }
    if !hil_runtime::bus::valid_instance(&a.instance) {
        return fail(
            2,
            format!(
                "--instance {:?} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -",
                a.instance
            ),
        );
    }
    // From here on SIGINT/SIGTERM only set the flag: the scope lets go of the bus itself.
    let stop = match hil_runtime::node_loop::stop_flag() {
        Ok(s) => s,
        Err(e) => return fail(1, format!("{e:#}")),
    };
    let graph = match graph_of(&a.instance, Duration::from_secs_f64(a.wait), &stop) {
        Ok(g) => g,
        Err(m) if !hil_runtime::instance::is_running(&a.instance) => {
            return fail(
                1,
                format!(
                    "{m}; the scope attaches to a running `hil run` of the graph's processes (an --in-process run has no bus to attach to)"
                ),
            );
        }
        Err(m) => return fail(1, m),
    };
    let signals = match Signals::resolve(&graph, &a.signals) {
        Ok(s) => s,
        Err(name) => return fail(2, unknown(&graph, &name)),
    };
    if a.window * graph.spec.rate_hz > MAX_WINDOW_CYCLES {
        return fail(
            2,
            format!(
                "--window {} s at {} Hz is more than {MAX_WINDOW_CYCLES} cycles; give a shorter window",
                a.window, graph.spec.rate_hz
            ),
        );
    }
    let (probe, watch) = match signals.watch(&a.instance, &graph, LAG) {
        Ok(x) => x,
        Err(e) => return fail(1, format!("{e:#}")),
    };
    let attached = Attached {
        instance: &a.instance,
        graph: &graph,
        signals: &signals,
        chosen: &signals.chosen,
        stop: &stop,
    };
    match (a.snapshot, &a.out) {
        (Some(n), Some(out)) => attached.snapshot(probe, watch, n, out),
        _ => attached.live(probe, watch, a.window),
    }
}

/// A scope attached to a running instance.
struct Attached<'a> {
    instance: &'a str,
    graph: &'a Graph,
    signals: &'a Signals,
    chosen: &'a [Signal],
    stop: &'a std::sync::atomic::AtomicBool,
}

impl Attached<'_> {
    /// Records `n` consecutive cycles and writes them to `out`.
    fn snapshot(&self, probe: Probe, mut watch: Watch, n: u64, out: &std::path::Path) -> ExitCode {
        let mut rec = Recording {
            n,
            rows: Vec::with_capacity(n.min(1 << 20) as usize),
            lost_cycles: 0,
            lost_reports: 0,
        };
        let mut checked = Instant::now();
        let mut ended = None;
        while !rec.full() && ended.is_none() {
            if let Err(e) = watch.poll(|r| rec.take(self.signals, r)) {
                return fail(1, format!("{e:#}"));
            }
            if rec.full() {
                break;
            }
            if self.stop.load(Ordering::Relaxed) {
                ended = Some("the snapshot was interrupted");
            } else if checked.elapsed() > Duration::from_millis(100) {
                checked = Instant::now();
                if !hil_runtime::instance::is_running(self.instance) {
                    let _ = watch.flush(|r| rec.take(self.signals, r));
                    ended = (!rec.full()).then_some("the run ended");
                }
            }
            std::thread::sleep(POLL);
        }
        drop(watch);
        drop(probe);
        let rows = rec.rows;
        if rec.lost_cycles > 0 {
            let reports = if rec.lost_reports > 0 {
                format!(" ({} cycle reports lost)", rec.lost_reports)
            } else {
                String::new()
            };
            eprintln!(
                "warning: {} of {} cycles lack a value (written NaN): a node missed its deadline or was down, or the scope fell {} cycles behind{reports}",
                rec.lost_cycles,
                rows.len(),
                hil_runtime::bus::BUFFER,
            );
        }
        if let Err(e) = self.write(out, &rows) {
            return fail(e.exit_code() as u8, e);
        }
        let span = match (rows.first(), rows.last()) {
            (Some(a), Some(b)) => format!("cycles {}–{}", a.0.cycle, b.0.cycle),
            _ => "no cycle".into(),
        };
        println!(
            "wrote {}: {span} of instance `{}`",
            out.display(),
            self.instance
        );
        match ended {
            // Interrupted (SIGINT/SIGTERM): 128 + SIGINT, as `hil run` does.
            Some(why) if self.stop.load(Ordering::Relaxed) => {
                fail(130, format!("{why} after {} of {n} cycles", rows.len()))
            }
            Some(why) => fail(1, format!("{why} after {} of {n} cycles", rows.len())),
            None => ExitCode::SUCCESS,
        }
    }

    /// The snapshot's columns (`cycle`, `t`, the signals with their units) and the run.
    fn meta(&self) -> hil_trace::Meta {
        let mut columns = vec![
            hil_trace::Column::new("cycle", "", "cycle number k"),
            hil_trace::Column::new("t", "s", "model time k·T"),
        ];
        columns.extend(self.chosen.iter().map(|c| {
            let what = if c.name == c.target {
                "recorded signal node.port.signal".to_string()
            } else {
                format!("named column, = {}", c.target)
            };
            hil_trace::Column::new(&c.name, &c.unit, what)
        }));
        let g = self.graph;
        hil_trace::Meta {
            graph: Some(g.file.display().to_string()),
            instance: Some(self.instance.to_string()),
            rate_hz: Some(g.spec.rate_hz),
            mode: Some(format!("{:?}", g.spec.mode).to_lowercase()),
            ..hil_trace::Meta::new(columns)
        }
    }

    /// Writes recorded cycles as a CSV trace (the trace crate's CSV sink: values in their
    /// round-trip form, the sidecar with the units) or PNG plots.
    fn write(
        &self,
        out: &std::path::Path,
        rows: &[(CycleReport, Vec<f64>)],
    ) -> Result<(), hil_tools::ToolError> {
        let io =
            |e: std::io::Error| hil_tools::ToolError::Runtime(format!("{}: {e}", out.display()));
        let png = out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !png {
            let mut sink = hil_trace::csv::CsvSink::create(out, &self.meta()).map_err(io)?;
            let mut row = Vec::with_capacity(self.chosen.len() + 2);
            for (r, values) in rows {
                row.clear();
                row.push(r.cycle as f64);
                row.push(r.t_ns as f64 * 1e-9);
                row.extend_from_slice(values);
                sink.row(&row).map_err(io)?;
            }
            let summary = hil_trace::Summary {
                rows: rows.len() as u64,
                ..hil_trace::Summary::default()
            };
            return Box::new(sink).finish(&summary).map_err(io);
        }
        let t: Vec<f64> = rows.iter().map(|(r, _)| r.t_ns as f64 * 1e-9).collect();
        let panels: Vec<Panel> = self
            .chosen
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let y: Vec<f64> = rows.iter().map(|(_, v)| v[i]).collect();
                Panel {
                    title: c.name.clone(),
                    x_label: "t (s)".into(),
                    y_label: label(c),
                    series: vec![Series::line(c.name.clone(), &t, &y)],
                    ..Panel::default()
                }
            })
            .collect();
        let columns = if panels.len() > 3 { 2 } else { 1 };
        let title = format!(
            "hil scope: instance {}, {} cycles",
            self.instance,
            rows.len()
        );
        draw_panels(out, &title, &panels, columns)
    }

    /// The live terminal view until q, Esc or Ctrl-C.
    fn live(&self, probe: Probe, watch: Watch, window: f64) -> ExitCode {
        let mut terminal = match ratatui::try_init() {
            Ok(t) => t,
            Err(e) => {
                ratatui::restore();
                return fail(1, format!("cannot open the terminal: {e}"));
            }
        };
        let mut view = View::new(self, window);
        let result = view.run(&mut terminal, probe, watch);
        ratatui::restore();
        match result {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => fail(1, format!("{e:#}")),
        }
    }
}

/// The cycles a snapshot has recorded.
struct Recording {
    /// Cycles wanted.
    n: u64,
    /// Each cycle's report and the value of every chosen signal (NaN: lost).
    rows: Vec<(CycleReport, Vec<f64>)>,
    /// Cycles with at least one value lost.
    lost_cycles: u64,
    /// Cycles whose report was lost (made up from the previous one).
    lost_reports: u64,
}

impl Recording {
    fn full(&self) -> bool {
        self.rows.len() as u64 >= self.n
    }

    fn take(&mut self, signals: &Signals, r: &CycleRow) {
        if self.full() {
            return;
        }
        let values: Vec<f64> = (0..signals.chosen.len())
            .map(|i| signals.value(i, r))
            .collect();
        self.lost_cycles += values.iter().any(|v| v.is_nan()) as u64;
        self.lost_reports += r.report_lost as u64;
        self.rows.push((r.report, values));
    }
}

/// A signal's axis label: its name and unit.
fn label(c: &Signal) -> String {
    if c.unit.is_empty() {
        c.name.clone()
    } else {
        format!("{} ({})", c.name, c.unit)
    }
}

/// What the live view shows: the rolling window and the counters since the scope attached.
struct View<'a> {
    scope: &'a Attached<'a>,
    window: f64,
    t: VecDeque<f64>,
    values: Vec<VecDeque<f64>>,
    last: Option<CycleReport>,
    first_cycle: Option<u64>,
    missed: u64,
    missed_by_node: Vec<u64>,
    fallback: u64,
    lost_cycles: u64,
    ended: bool,
}

impl<'a> View<'a> {
    fn new(scope: &'a Attached<'a>, window: f64) -> View<'a> {
        View {
            scope,
            window,
            t: VecDeque::new(),
            values: scope.chosen.iter().map(|_| VecDeque::new()).collect(),
            last: None,
            first_cycle: None,
            missed: 0,
            missed_by_node: vec![0; scope.graph.nodes.len()],
            fallback: 0,
            lost_cycles: 0,
            ended: false,
        }
    }

    fn push(&mut self, row: &CycleRow) {
        let r = row.report;
        let t = r.t_ns as f64 * 1e-9;
        self.first_cycle.get_or_insert(r.cycle);
        self.last = Some(r);
        self.t.push_back(t);
        let mut lost = false;
        for (i, q) in self.values.iter_mut().enumerate() {
            let v = self.scope.signals.value(i, row);
            lost |= v.is_nan();
            q.push_back(v);
        }
        self.lost_cycles += lost as u64;
        self.missed += (r.miss_mask != 0) as u64;
        for (i, m) in self.missed_by_node.iter_mut().enumerate() {
            *m += (r.miss_mask >> i) & 1;
        }
        self.fallback += (r.fallback != 0) as u64;
        while self.t.front().is_some_and(|&t0| t0 < t - self.window) {
            self.t.pop_front();
            for q in &mut self.values {
                q.pop_front();
            }
        }
    }

    fn run(
        &mut self,
        terminal: &mut ratatui::DefaultTerminal,
        probe: Probe,
        watch: Watch,
    ) -> anyhow::Result<()> {
        use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
        let mut attached = Some((probe, watch));
        let mut checked = Instant::now();
        let mut drawn: Option<Instant> = None;
        loop {
            if let Some((_, w)) = &mut attached {
                w.poll(|r| self.push(r))?;
                if checked.elapsed() > Duration::from_millis(200) {
                    checked = Instant::now();
                    if !hil_runtime::instance::is_running(self.scope.instance) {
                        w.flush(|r| self.push(r))?;
                        // Let go of the bus at once: the run is gone.
                        attached = None;
                        self.ended = true;
                    }
                }
            }
            if drawn.is_none_or(|d| d.elapsed() >= REDRAW) {
                terminal.draw(|f| self.draw(f))?;
                drawn = Some(Instant::now());
            }
            if self.scope.stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if event::poll(POLL)? {
                match event::read()? {
                    Event::Key(k) if k.kind == KeyEventKind::Press => {
                        let ctrl_c = k.code == KeyCode::Char('c')
                            && k.modifiers.contains(KeyModifiers::CONTROL);
                        if ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) {
                            return Ok(());
                        }
                    }
                    Event::Resize(..) => drawn = None,
                    _ => {}
                }
            }
        }
    }

    fn header(&self) -> ratatui::text::Line<'static> {
        use ratatui::style::{Color, Style};
        use ratatui::text::{Line, Span};
        let g = self.scope.graph;
        let mut spans = vec![Span::styled(
            format!(
                " hil scope · {} · {} Hz {:?}",
                self.scope.instance, g.spec.rate_hz, g.spec.mode
            ),
            Style::new().fg(Color::Cyan),
        )];
        let Some(r) = self.last else {
            spans.push(Span::raw(" · waiting for cycles · q quits"));
            return Line::from(spans);
        };
        let by_node: Vec<String> = self
            .missed_by_node
            .iter()
            .enumerate()
            .filter(|(_, m)| **m > 0)
            .map(|(i, m)| format!("{} {m}", g.nodes[i].name))
            .collect();
        let misses = if by_node.is_empty() {
            format!("{}", self.missed)
        } else {
            format!("{} ({})", self.missed, by_node.join(", "))
        };
        spans.push(Span::raw(format!(
            " · cycle {} · t {:.3} s · since cycle {}: misses {misses}, fallback {}, lost {}",
            r.cycle,
            r.t_ns as f64 * 1e-9,
            self.first_cycle.unwrap_or(r.cycle),
            self.fallback,
            self.lost_cycles
        )));
        if self.ended {
            spans.push(Span::styled(
                " · the run has ended",
                Style::new().fg(Color::Red),
            ));
        }
        spans.push(Span::raw(" · q quits"));
        Line::from(spans)
    }

    fn draw(&mut self, f: &mut ratatui::Frame) {
        use ratatui::layout::{Constraint, Layout};
        use ratatui::style::{Color, Modifier, Style};
        use ratatui::symbols::Marker;
        use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Row, Table};
        const COLORS: [Color; 6] = [
            Color::Yellow,
            Color::Cyan,
            Color::Green,
            Color::Magenta,
            Color::LightRed,
            Color::LightBlue,
        ];
        let n = self.values.len();
        let [top, charts, table] = Layout::vertical([
            Constraint::Length(1),
            Constraint::Min(3),
            Constraint::Length(n as u16 + 3),
        ])
        .areas(f.area());
        f.render_widget(Paragraph::new(self.header()), top);

        let t_end = self.t.back().copied().unwrap_or(self.window);
        let x = [t_end - self.window, t_end];
        let t = self.t.make_contiguous().to_vec();
        let mut stats = Vec::with_capacity(n);
        let rects = Layout::vertical(vec![Constraint::Ratio(1, n as u32); n]).split(charts);
        for (i, c) in self.scope.chosen.iter().enumerate() {
            let v = self.values[i].make_contiguous();
            let finite = v.iter().copied().filter(|v| v.is_finite());
            let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
            stats.push((v.last().copied(), lo, hi));
            let width = rects[i].width.max(8) as usize;
            let points: Vec<(f64, f64)> = decimate(&t, v, 4 * width)
                .into_iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            let y = if lo <= hi {
                let pad = if hi > lo {
                    0.05 * (hi - lo)
                } else {
                    lo.abs().max(1.0) * 0.5
                };
                [lo - pad, hi + pad]
            } else {
                [-1.0, 1.0]
            };
            let color = COLORS[i % COLORS.len()];
            let chart = Chart::new(vec![
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::new().fg(color))
                    .data(&points),
            ])
            .block(Block::bordered().title(format!(" {} ", label(c))))
            .x_axis(
                Axis::default()
                    .bounds(x)
                    .labels([format!("{:.2} s", x[0]), format!("{:.2} s", x[1])]),
            )
            .y_axis(
                Axis::default()
                    .bounds(y)
                    .labels([sig(y[0], 4), sig(y[1], 4)]),
            )
            .legend_position(None);
            f.render_widget(chart, rects[i]);
        }

        let fmt = |v: Option<f64>| {
            v.filter(|v| v.is_finite())
                .map_or("—".to_string(), |v| sig(v, 6))
        };
        let rows =
            self.scope
                .chosen
                .iter()
                .zip(&stats)
                .enumerate()
                .map(|(i, (c, &(last, lo, hi)))| {
                    Row::new(vec![
                        c.name.clone(),
                        c.unit.clone(),
                        fmt(last),
                        fmt(Some(lo)),
                        fmt(Some(hi)),
                    ])
                    .style(Style::new().fg(COLORS[i % COLORS.len()]))
                });
        let widths = [
            Constraint::Fill(3),
            Constraint::Length(8),
            Constraint::Fill(1),
            Constraint::Fill(1),
            Constraint::Fill(1),
        ];
        let head = Row::new(["signal", "unit", "last", "min", "max"])
            .style(Style::new().add_modifier(Modifier::BOLD));
        let title = format!(" over the last {} s of model time ", sig(self.window, 4));
        f.render_widget(
            Table::new(rows, widths)
                .header(head)
                .block(Block::bordered().title(title)),
            table,
        );
    }
}
