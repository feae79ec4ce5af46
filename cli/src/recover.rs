//! `dexrig recover BROKEN.mcap --out FIXED.mcap [--force] [--json]`: salvage everything
//! readable from a broken MCAP file (a writer killed before its summary, a file cut at any
//! byte, corrupt bytes anywhere) and rewrite it as a valid MCAP with a summary and indexes.
//! Prints what was recovered and what was lost (messages, chunks, bytes, per topic, the first
//! problems), or the report as one JSON object. The scanner never panics on any input; see
//! `dexrig_salvage`.
//!
//! **The output** follows `dexrig_files`' rule: an existing `--out` is replaced only with
//! `--force`, the input never (also through a link), a device, FIFO or folder never; it is
//! written to a temporary file beside it and renamed once complete, so a failed or interrupted
//! recover leaves no partial file. A file in which nothing at all is readable (no schema,
//! channel, message, metadata or attachment) is an error and writes nothing.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::{bail, Context};
use dexrig_salvage::{RecoverReport, Salvager};

/// Arguments of `dexrig recover`.
#[derive(clap::Args, Debug)]
pub struct RecoverArgs {
    /// The broken MCAP file.
    #[arg(value_name = "BROKEN.mcap")]
    pub input: PathBuf,
    /// Where to write the recovered file (never the input itself).
    #[arg(long, value_name = "FIXED.mcap")]
    pub out: PathBuf,
    /// Replace an existing --out.
    #[arg(long)]
    pub force: bool,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Salvages `args.input` into `args.output` by the output rule; the report.
///
/// # Errors
/// The output may not be written there (see the module docs), the input cannot be read or
/// is not MCAP at all, nothing in it is readable, or the output cannot be written (the error
/// names the file). Damage inside the input is reported, not an error.
pub fn recover(args: &RecoverArgs) -> anyhow::Result<RecoverReport> {
    let mut out = dexrig_files::OutputFile::create(
        &args.out,
        &dexrig_files::OutputRule {
            force: args.force,
            inputs: &[&args.input],
            what: "--out",
        },
    )?;
    let file = dexrig_files::open_regular(&args.input, "the recording to recover")?;
    let mut salvager = Salvager::new(file, &args.input)?;
    let name = args.out.display().to_string();
    let write = |e: mcap::McapError| {
        let cause = match e {
            mcap::McapError::Io(io) => io.to_string(),
            e => e.to_string(),
        };
        anyhow::anyhow!("{name}: cannot write the recovered recording: {cause}")
    };
    let kept;
    {
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile(salvager.profile().unwrap_or(""))
            .library(concat!("dexrig-recover/", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(out.file()))
            .map_err(write)?;
        kept = dexrig_salvage::copy_salvaged(&mut salvager, &mut writer).map_err(|e| match e {
            dexrig_salvage::CopyError::Read(e) => anyhow::Error::from(e),
            dexrig_salvage::CopyError::Write(e) => write(e),
        })?;
        if kept == 0 {
            let report = salvager.report();
            bail!(
                "{}: no MCAP record is readable in it ({} bytes{}): nothing to recover; {} not written",
                args.input.display(),
                report.bytes_total,
                report
                    .damage_summary()
                    .map_or_else(String::new, |d| format!("; {d}")),
                args.out.display()
            );
        }
        writer.finish().map_err(write)?;
        let mut buffered = writer.into_inner();
        buffered
            .flush()
            .with_context(|| format!("{name}: cannot write the recovered recording"))?;
    }
    let mut report = salvager.report().clone();
    report.errors.shrink_to_fit();
    out.commit()?;
    Ok(report)
}

/// Runs `dexrig recover`.
///
/// # Errors
/// As [`recover`].
pub fn run(args: &RecoverArgs) -> anyhow::Result<()> {
    let report = recover(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{} -> {}", args.input.display(), args.out.display());
        let mut text = Vec::new();
        report.write_human(&mut text)?;
        print!("{}", String::from_utf8_lossy(&text));
    }
    Ok(())
}

/// Runs `dexrig recover` as a command: SIGINT, SIGTERM and SIGHUP remove the unfinished
/// output.
///
/// # Errors
/// As [`recover`].
pub fn command(a: RecoverArgs) -> anyhow::Result<std::process::ExitCode> {
    crate::cmd::remove_outputs_on_stop("recover")?;
    run(&a)?;
    Ok(std::process::ExitCode::SUCCESS)
}
