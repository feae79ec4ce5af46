//! `dexrig fit`: a recording fitted again offline by the daemon's tracker
//! ([`dexrig_track::offline`]), with a progress bar on stderr when it is a terminal.

use std::io::IsTerminal;
use std::path::PathBuf;

use dexrig_track::offline::{fit_recording, FitOptions, FitSummary, Progress};

/// The command's arguments.
#[derive(Debug, Clone)]
pub struct FitCmd {
    /// The recording.
    pub recording: PathBuf,
    /// The configuration (`None`: the recorded one).
    pub config: Option<PathBuf>,
    /// The output recording.
    pub out: PathBuf,
    /// Start at the snapshot at or before this many seconds.
    pub from_s: Option<f64>,
    /// Solver threads.
    pub threads: Option<usize>,
    /// Start from the recorded truth.
    pub init_from_truth: bool,
    /// Replace an existing output.
    pub force: bool,
}

/// Runs it.
///
/// # Errors
/// The output may not be written (it exists without `--force`, it is an input, a device,
/// FIFO or folder), the recording cannot be fitted, or no set was fitted (see
/// [`dexrig_track::offline::OfflineError`]); nothing is written then.
pub fn run(c: &FitCmd) -> anyhow::Result<FitSummary> {
    let opts = FitOptions {
        recording: c.recording.clone(),
        config: c.config.clone(),
        out: c.out.clone(),
        from_s: c.from_s,
        threads: c.threads,
        init_from_truth: c.init_from_truth.then_some(true),
        force: c.force,
    };
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {bytes}/{total_bytes} {msg} (ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let t0 = std::time::Instant::now();
    let mut on_set = |p: Progress| {
        if let Some(b) = &bar {
            b.set_length(p.bytes_total);
            b.set_position(p.bytes_read);
            let rate = p.sets as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            b.set_message(format!("{} sets, {rate:.1} sets/s", p.sets));
        }
    };
    let r = fit_recording(&opts, &mut on_set);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    Ok(r?)
}

/// The summary for a person.
pub fn print(s: &FitSummary) {
    println!(
        "dexrig fit: {} sets in {:.1} s ({:.1} sets/s) from {} into {} (configuration: {}){}",
        s.sets,
        s.seconds,
        s.sets_per_s,
        s.recording,
        s.out,
        s.config,
        if s.truncated {
            "; the recording ends mid-file: fitted up to its last readable set"
        } else {
            ""
        }
    );
    if let Some(seq) = s.from_sequence {
        println!("  started after the snapshot of set {seq}");
    }
    if let (Some(a), Some(h)) = (&s.object_add_s_mm, &s.hand_mpjpe_mm) {
        println!(
            "  against the recorded truth: object ADD-S mean {:.1} mm (max {:.1}), hand MPJPE mean {:.1} mm (max {:.1})",
            a.mean, a.max, h.mean, h.max
        );
    }
    println!(
        "  hand acquisitions {}, switches {}, hand lost in {} sets, objects lost in {} sets, {} re-initialisations",
        s.hand_acquisitions, s.hand_switches, s.hand_lost, s.object_lost, s.reinits
    );
}

/// The command's arguments.
#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// The recording (MCAP written by dexrig-fitd, with depth of every set).
    pub recording: PathBuf,
    /// The daemon configuration; default: the one recorded in the file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The output recording.
    #[arg(long)]
    pub out: PathBuf,
    /// Start from the tracker's snapshot (`/fit/state`) at or before this many seconds after
    /// the first set.
    #[arg(long, value_parser = crate::flag::from_s)]
    pub from_s: Option<f64>,
    /// Solver threads, 1–256 (default: the configuration's).
    #[arg(long, value_parser = crate::flag::threads)]
    pub threads: Option<usize>,
    /// Start hand and objects from the recorded truth (default: as the recording was made).
    #[arg(long)]
    pub init_from_truth: bool,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig fit`: SIGINT, SIGTERM and SIGHUP remove the unfinished output; the summary,
/// as JSON with `--json`.
///
/// # Errors
/// As [`run`].
pub fn command(a: FitArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("fit")?;
    let s = run(&FitCmd {
        recording: a.recording,
        config: a.config,
        out: a.out,
        from_s: a.from_s,
        threads: a.threads,
        init_from_truth: a.init_from_truth,
        force: a.force,
    })?;
    crate::cmd::report(&s, a.json, print)?;
    Ok(std::process::ExitCode::SUCCESS)
}
