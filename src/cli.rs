//! Stage 6a: the command-line transport. `run` writes the event stream as NDJSON to stdout,
//! one event per line, flushed as produced. Exit codes: 0 done, 1 failed mid-run, 2 invalid
//! input (RFC 9457 problem document on stderr, nothing on stdout), 3 a criterion failed.

use crate::error::InputError;
use crate::events::Event;
use crate::model::{Limits, RunRequest};
use crate::pipeline::{self, Control, Outcome};
use crate::problem::Problem;
use clap::{Parser, Subcommand};
use std::io::{Read, Write};
use std::ops::ControlFlow;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "excavator-dyn",
    version,
    about = "How a hydraulic excavator oscillates and how close it comes to tipping"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// `measure --help`: the channels and their units (paper Table 2).
const MEASURE_HELP: &str = "\
Reconstruct the generalized coordinates from a measured run (paper §4.2, docs/model.md §8) and \
report their indicators; NDJSON `measurement`, `sample` × N, `summary` on stdout.

Input: CSV with a header row of channel names and time first (lines starting with # are \
comments), or JSON {\"t\": [...], \"c1\": [...], ...}. Any subset of the channels; units:
  t              time [s], first column, increasing
  c1             vertical displacement of the undercarriage at the sensor [m]
  c2             platform (slew) angle [rad]
  c3, c4, c5     boom, stick, bucket cylinder length, pin to pin [m]
  p21, p22       slew motor line pressures [MPa]
  p31 … p52      cylinder chamber pressures [MPa]: pi1 head side, pi2 rod side
                 (i = 3 boom, 4 stick, 5 bucket)

θ1 by eq. 20 (with --sensor-a1 and --footprint-length), θ0 = c1 + a1·tan θ1, θ2 = c2, \
θ3…θ5 by inverting the machine's cylinder length functions. A synthetic example with its \
format: api/examples/measured-run-synthetic.csv.";

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve the HTTP API (default machine at GET /v1/examples).
    Serve(crate::service::ServeArgs),
    /// Run a request (FILE, or - for stdin): NDJSON events on stdout.
    Run {
        /// Request JSON file, or - for standard input.
        file: String,
    },
    /// System, modes and static reactions only, no time integration.
    Modes {
        /// Request JSON file, or - for standard input.
        file: String,
    },
    /// Validate a request: exit 0 when valid, 2 with the problem document on stderr.
    Validate {
        /// Request JSON file, or - for standard input.
        file: String,
    },
    /// The critical disturbance (FILE, or - for stdin: a run request, optionally with
    /// `coordinate` and `max_scale`): bisect the initial condition's scale at which the far
    /// track lifts and the machine tips, with the nonlinear model. NDJSON `critical`,
    /// `probe` × N, `critical_summary`.
    Critical {
        /// Request JSON file, or - for standard input.
        file: String,
    },
    /// Run a parameter sweep (FILE, or - for stdin): NDJSON `sweep`, `case` × N, `sweep_summary`.
    Sweep {
        /// Sweep request JSON file, or - for standard input.
        file: String,
        /// Evaluate only every N-th case starting at I (e.g. 0/4), overriding the request.
        #[arg(long)]
        shard: Option<crate::sweep::Shard>,
        /// Worker threads (default: the number of CPUs).
        #[arg(long)]
        jobs: Option<usize>,
        /// Write the `case` lines in index order. Without it they come as the cases finish,
        /// which with several workers is not index order (each line carries its `index`).
        #[arg(long)]
        ordered: bool,
    },
    /// Reconstruct θ from a measured run (paper §4.2): CSV (header row, time first) or a JSON
    /// series {"t": [...], "c1": [...], ...}; NDJSON `measurement`, `sample` × N, `summary`.
    #[command(long_about = MEASURE_HELP)]
    Measure {
        /// Measurement file (.csv or .json), or - for standard input; channel units above.
        file: String,
        /// The machine: a run request or an excavator model JSON (default: the embedded one).
        #[arg(long)]
        model: Option<String>,
        /// a1: sensor position along the footprint [m] (eq. 20; default 0).
        #[arg(long)]
        sensor_a1: Option<f64>,
        /// L: track footprint length [m] (default: the machine's bearing length).
        #[arg(long)]
        footprint_length: Option<f64>,
        /// Also simulate the same machine and pose and report measured/simulated ratios.
        #[arg(long)]
        simulate: bool,
    },
    /// Print the run request of the embedded 16 t machine.
    Example {
        /// Oil temperature [°C] (the paper's cases: 80 and 90).
        #[arg(long, default_value_t = 80.0)]
        temperature_c: f64,
        /// An embedded example by name instead (see `--list`).
        #[arg(long)]
        name: Option<String>,
        /// List the embedded examples' names.
        #[arg(long)]
        list: bool,
    },
}

fn read_input(file: &str) -> Result<Vec<u8>, String> {
    if file == "-" {
        let mut buf = Vec::new();
        std::io::stdin()
            .read_to_end(&mut buf)
            .map_err(|e| format!("cannot read standard input: {e}"))?;
        Ok(buf)
    } else {
        std::fs::read(file).map_err(|e| format!("cannot read {file}: {e}"))
    }
}

fn print_problem(e: &InputError) {
    let p = Problem::from(e);
    let text = serde_json::to_string_pretty(&p).unwrap_or_else(|_| p.detail.clone());
    eprintln!("{text}");
}

fn prepare(file: &str) -> Result<pipeline::Prepared, ExitCode> {
    let bytes = read_input(file).map_err(|e| {
        eprintln!("excavator-dyn: {e}");
        ExitCode::from(2)
    })?;
    pipeline::prepare_bytes(&bytes, &Limits::default()).map_err(|e| {
        print_problem(&e);
        ExitCode::from(2)
    })
}

/// How long a line that `batched` says may wait stays in the buffer at most, while the run
/// goes on producing: one write per [`FLUSH_AGE`] or per 64 KiB instead of one per sample
/// (2001 writes of the default run were a third of its whole process's system time).
const FLUSH_AGE: std::time::Duration = std::time::Duration::from_millis(20);

/// NDJSON on stdout; a closed pipe stops the run. Every line is flushed as it is written,
/// except those marked batched (samples), which go out with the next line that is not
/// (headers, progress, summary, error), when the buffer is full, or when [`FLUSH_AGE`] has
/// passed since the last write.
struct NdjsonOut {
    out: std::io::BufWriter<std::io::StdoutLock<'static>>,
    line: Vec<u8>,
    flushed: std::time::Instant,
}

impl NdjsonOut {
    fn new() -> NdjsonOut {
        NdjsonOut {
            out: std::io::BufWriter::with_capacity(64 << 10, std::io::stdout().lock()),
            line: Vec::with_capacity(1 << 10),
            flushed: std::time::Instant::now(),
        }
    }

    /// One line: `write` appends its JSON. A batched line is not flushed here; the caller
    /// calls [`Self::flush_if_due`] after it, or after a batch of them.
    fn line(&mut self, batched: bool, write: impl FnOnce(&mut Vec<u8>)) -> ControlFlow<()> {
        self.line.clear();
        write(&mut self.line);
        self.line.push(b'\n');
        if self.out.write_all(&self.line).is_err() {
            return ControlFlow::Break(());
        }
        if batched {
            ControlFlow::Continue(())
        } else {
            self.flush()
        }
    }

    /// Flush when [`FLUSH_AGE`] has passed since the last write.
    fn flush_if_due(&mut self) -> ControlFlow<()> {
        if self.flushed.elapsed() >= FLUSH_AGE {
            self.flush()
        } else {
            ControlFlow::Continue(())
        }
    }

    fn flush(&mut self) -> ControlFlow<()> {
        self.flushed = std::time::Instant::now();
        if self.out.flush().is_ok() {
            ControlFlow::Continue(())
        } else {
            ControlFlow::Break(())
        }
    }
}

/// Write values as NDJSON to stdout ([`NdjsonOut`]), those `batched` says may wait batched.
fn ndjson_writer<T: JsonLine>(batched: fn(&T) -> bool) -> impl FnMut(&T) -> ControlFlow<()> {
    let mut out = NdjsonOut::new();
    move |ev: &T| {
        let batched = batched(ev);
        out.line(batched, |line| ev.write_json(line))?;
        if batched {
            out.flush_if_due()
        } else {
            ControlFlow::Continue(())
        }
    }
}

/// A value written as one line of JSON: through serde, unless the type has a faster way
/// to the same bytes (a run's `sample` events, [`Event::write_json`]).
trait JsonLine: serde::Serialize {
    fn write_json(&self, out: &mut Vec<u8>) {
        // Plain data: serialization into memory cannot fail.
        let _ = serde_json::to_writer(out, self);
    }
}

impl JsonLine for Event {
    fn write_json(&self, out: &mut Vec<u8>) {
        Event::write_json(self, out);
    }
}

impl JsonLine for crate::sweep::SweepEvent {}
impl JsonLine for crate::measure::MeasureEvent {}
impl JsonLine for crate::critical::CriticalStreamEvent {}

/// Never batched: every line is flushed as it is written.
fn each_line<T>(_: &T) -> bool {
    false
}

/// A progress bar for the cases of a sweep on stderr (cases done, elapsed, ETA), drawn only
/// when stderr is a terminal: a redirected stderr, a pipe or a CI log gets nothing.
fn sweep_progress(cases: usize) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(cases as u64), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix} [{bar:30}] {pos}/{len} cases, {elapsed} elapsed, ETA {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix("sweep");
    bar
}

/// A progress bar for a run's long stages on stderr (the stage, how far, elapsed), fed by
/// the `progress` events; drawn only when stderr is a terminal, and only once a stage has
/// run for half a second (a run that takes less has no `progress` event).
fn run_progress() -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(1000), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>8} [{bar:30}] {percent:>3}%, {elapsed} elapsed")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// The run's events as NDJSON on stdout (samples batched, see [`ndjson_writer`]), its
/// `progress` events also on `bar`.
fn stdout_sink(bar: &indicatif::ProgressBar) -> impl FnMut(Event) -> ControlFlow<()> + '_ {
    let mut write = ndjson_writer::<Event>(|e| matches!(e, Event::Sample(_)));
    move |ev: Event| {
        show_progress(bar, &ev);
        write(&ev)
    }
}

/// A `progress` event on the bar.
fn show_progress(bar: &indicatif::ProgressBar, ev: &Event) {
    if let Event::Progress(p) = ev {
        if bar.message() != p.stage {
            bar.reset_elapsed();
            bar.set_message(p.stage.clone());
        }
        bar.set_position((p.fraction * 1000.0).round() as u64);
    }
}

/// A run's stream as NDJSON on stdout, as [`stdout_sink`] writes it, but with its samples
/// taken a batch at a time and each written from the batch (no event is built for it); the
/// flush is due at most once a batch (the run hands a batch on within
/// 10 ms of its first sample), not read off the clock for every line.
fn run_to_stdout(
    p: &pipeline::Prepared,
    control: &Control,
    bar: &indicatif::ProgressBar,
) -> Outcome {
    let out = std::cell::RefCell::new(NdjsonOut::new());
    // Every sample comes through `samples`: each other event is flushed as it comes.
    let mut events = |ev: Event| {
        show_progress(bar, &ev);
        out.borrow_mut().line(false, |line| ev.write_json(line))
    };
    let mut samples = |batch: &pipeline::SampleBatch| {
        let mut out = out.borrow_mut();
        (0..batch.len())
            .try_for_each(|i| out.line(true, |line| batch.sample(i).write_json(line)))?;
        out.flush_if_due()
    };
    p.run_batched(control, &mut events, &mut samples)
}

/// Prepare a run for the command line: one system per process, so a small one keeps
/// faer from starting its thread pool ([`crate::linalg::threads_for`]), and the direct
/// thread gets a CPU of its own ([`pipeline::spread_direct_thread`]).
fn prepare_run(file: &str) -> Result<pipeline::Prepared, ExitCode> {
    let p = prepare(file)?;
    crate::linalg::threads_for(p.assembled.system.dofs());
    pipeline::spread_direct_thread();
    Ok(p)
}

/// Build a measurement from the CLI's pieces; refusals print the problem document.
fn measure_request(
    file: &str,
    model: Option<&str>,
    a1: Option<f64>,
    footprint: Option<f64>,
    simulate: bool,
) -> Result<crate::measure::PreparedMeasurement, ExitCode> {
    use crate::measure::{parse_csv, PreparedMeasurement, SensorGeometry, Series};
    let fail = |e: InputError| {
        print_problem(&e);
        ExitCode::from(2)
    };
    let bytes = read_input(file).map_err(|e| {
        eprintln!("excavator-dyn: {e}");
        ExitCode::from(2)
    })?;
    let text = String::from_utf8_lossy(&bytes);
    let series = if text.trim_start().starts_with('{') {
        let mut cols: std::collections::BTreeMap<String, Vec<f64>> =
            crate::model::request::parse_json(&bytes).map_err(fail)?;
        let t = cols.remove("t").ok_or_else(|| {
            fail(InputError::Invalid(vec![crate::error::Violation::new(
                "/t",
                "a time column `t` [s] is required",
            )]))
        })?;
        crate::measure::check_series(Series { t, channels: cols }, "").map_err(fail)?
    } else {
        parse_csv(&text).map_err(fail)?
    };
    let model = match model {
        None => None,
        Some(path) => {
            let bytes = read_input(path).map_err(|e| {
                eprintln!("excavator-dyn: {e}");
                ExitCode::from(2)
            })?;
            // A whole run request, or just its model.
            match RunRequest::parse(&bytes) {
                Ok(r) => Some(r.model),
                Err(_) => Some(crate::model::request::parse_json(&bytes).map_err(fail)?),
            }
        }
    };
    let sensor = SensorGeometry {
        a1_m: a1.unwrap_or(0.0),
        footprint_length_m: footprint,
    };
    PreparedMeasurement::new(series, model, None, sensor, simulate, &Limits::default())
        .map_err(fail)
}

fn exit_for(outcome: Outcome) -> ExitCode {
    match outcome {
        Outcome::Completed {
            verdict: Some(false),
        } => ExitCode::from(3),
        Outcome::Completed { .. } => ExitCode::SUCCESS,
        Outcome::Failed(_) | Outcome::Cancelled => ExitCode::from(1),
    }
}

/// `excavator-dyn run FILE`, the command line's hot path (a CI job's or a script's one
/// run per process), without clap: the same [`Cli`] clap builds from these arguments, and
/// `None` for every other command line, which clap then parses. Clap's parser costs a run
/// ~0.3 ms of its start-up, most of it the first touch of its code (docs/performance.md).
pub fn run_fast_path(args: impl IntoIterator<Item = std::ffi::OsString>) -> Option<Cli> {
    let mut args = args.into_iter().skip(1);
    let (command, file) = (args.next()?, args.next()?);
    let file = file.into_string().ok()?;
    let plain = file == "-" || !(file.is_empty() || file.starts_with('-'));
    (command == "run" && plain && args.next().is_none()).then_some(Cli {
        command: Command::Run { file },
    })
}

/// Run the command line.
pub fn main_with(cli: Cli) -> ExitCode {
    match cli.command {
        Command::Serve(args) => match crate::service::serve(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("excavator-dyn: {e}");
                ExitCode::from(1)
            }
        },
        Command::Run { file } => match prepare_run(&file) {
            Ok(p) => {
                let control = Control::new(p.limits.max_wall_time_s);
                let bar = run_progress();
                let outcome = run_to_stdout(&p, &control, &bar);
                bar.finish_and_clear();
                exit_for(outcome)
            }
            Err(code) => code,
        },
        Command::Modes { file } => match prepare_run(&file) {
            Ok(p) => {
                let control = Control::new(p.limits.max_wall_time_s);
                let bar = run_progress();
                let outcome = p.modes(&control, &mut stdout_sink(&bar));
                bar.finish_and_clear();
                exit_for(outcome)
            }
            Err(code) => code,
        },
        Command::Validate { file } => match prepare(&file) {
            Ok(_) => ExitCode::SUCCESS,
            Err(code) => code,
        },
        Command::Sweep {
            file,
            shard,
            jobs,
            ordered,
        } => {
            let bytes = match read_input(&file) {
                Ok(b) => b,
                Err(e) => {
                    eprintln!("excavator-dyn: {e}");
                    return ExitCode::from(2);
                }
            };
            let sweep = match crate::sweep::prepare(&bytes, &Limits::default(), shard) {
                Ok(s) => s,
                Err(e) => {
                    print_problem(&e);
                    return ExitCode::from(2);
                }
            };
            let workers =
                jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let control = Control::unlimited();
            let mut failed = false;
            let mut verdict_failed = false;
            let mut write = ndjson_writer(each_line);
            let progress = sweep_progress(sweep.case_count());
            let mut sink = |ev: crate::sweep::SweepEvent| {
                match &ev {
                    crate::sweep::SweepEvent::SweepSummary(s) => {
                        failed = s.failed > 0;
                        verdict_failed = s.verdict_failed > 0;
                    }
                    crate::sweep::SweepEvent::Case(_) => progress.inc(1),
                    _ => {}
                }
                write(&ev)
            };
            let outcome = if ordered {
                sweep.run_ordered(workers, &control, &mut sink)
            } else {
                sweep.run(workers, &control, &mut sink)
            };
            progress.finish_and_clear();
            match outcome {
                Outcome::Completed { .. } if failed => ExitCode::from(1),
                Outcome::Completed { .. } if verdict_failed => ExitCode::from(3),
                Outcome::Completed { .. } => ExitCode::SUCCESS,
                _ => ExitCode::from(1),
            }
        }
        Command::Measure {
            file,
            model,
            sensor_a1,
            footprint_length,
            simulate,
        } => match measure_request(
            &file,
            model.as_deref(),
            sensor_a1,
            footprint_length,
            simulate,
        ) {
            Ok(m) => {
                let mut write =
                    ndjson_writer(|e| matches!(e, crate::measure::MeasureEvent::Sample(_)));
                exit_for(m.run(&mut |ev| write(&ev)))
            }
            Err(code) => code,
        },
        Command::Critical { file } => {
            let bytes = match read_input(&file) {
                Ok(b) => b,
                Err(e) => {
                    eprintln!("excavator-dyn: {e}");
                    return ExitCode::from(2);
                }
            };
            match crate::critical::prepare(&bytes, &Limits::default()) {
                Ok(study) => {
                    let mut write = ndjson_writer(each_line);
                    exit_for(study.run(&Control::unlimited(), &mut |ev| write(&ev)))
                }
                Err(e) => {
                    print_problem(&e);
                    ExitCode::from(2)
                }
            }
        }
        Command::Example {
            temperature_c,
            name,
            list,
        } => {
            if list {
                for n in crate::examples::names() {
                    println!("{n}");
                }
                return ExitCode::SUCCESS;
            }
            let request: RunRequest = match name {
                Some(n) => match crate::examples::by_name(&n) {
                    Some(r) => r,
                    None => {
                        eprintln!(
                            "excavator-dyn: no example named {n:?}; known: {}",
                            crate::examples::names().join(", ")
                        );
                        return ExitCode::from(2);
                    }
                },
                None => crate::examples::default_request(temperature_c),
            };
            match serde_json::to_string_pretty(&request) {
                Ok(s) => {
                    println!("{s}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("excavator-dyn: {e}");
                    ExitCode::from(1)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path takes exactly the command lines it can build as clap would, and builds
    /// them the same; everything else is left to clap.
    #[test]
    fn the_run_fast_path_builds_what_clap_builds() {
        let taken = [
            &["run", "request.json"][..],
            &["run", "-"],
            &["run", "dir/ä b.json"],
        ];
        let left = [
            &[][..],
            &["run"],
            &["run", ""],
            &["run", "--help"],
            &["run", "-x"],
            &["run", "--", "a.json"],
            &["run", "a.json", "b.json"],
            &["modes", "a.json"],
            &["serve"],
            &["--version"],
        ];
        let argv = |a: &[&str]| {
            std::iter::once("excavator-dyn")
                .chain(a.iter().copied())
                .map(std::ffi::OsString::from)
                .collect::<Vec<_>>()
        };
        for a in taken {
            let fast = run_fast_path(argv(a)).unwrap_or_else(|| panic!("{a:?} not taken"));
            let clap = Cli::try_parse_from(argv(a)).unwrap();
            assert_eq!(format!("{fast:?}"), format!("{clap:?}"), "{a:?}");
        }
        for a in left {
            assert!(run_fast_path(argv(a)).is_none(), "{a:?} taken");
        }
    }
}
