//! `dexrig recover BROKEN.mcap --out FIXED.mcap [--json]`: salvage everything readable from
//! a broken MCAP file (a writer killed before its summary, a file cut at any byte, corrupt
//! bytes anywhere) and rewrite it as a valid MCAP with a summary and indexes. Prints what was
//! recovered and what was lost (messages, chunks, bytes, per topic, the first problems), or
//! the report as one JSON object. The scanner never panics on any input; see
//! `dexrig_salvage`.

use std::path::PathBuf;

use anyhow::Context;

/// Arguments of `dexrig recover`.
#[derive(clap::Args, Debug)]
pub struct RecoverArgs {
    /// The broken MCAP file.
    #[arg(value_name = "BROKEN.mcap")]
    pub input: PathBuf,
    /// Where to write the recovered file (never the input itself).
    #[arg(long, value_name = "FIXED.mcap")]
    pub out: PathBuf,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig recover`.
///
/// # Errors
/// If `--out` is the input, or the input cannot be read (or is not MCAP at all), or the
/// output cannot be written. Damage inside the input is reported, not an error.
pub fn run(args: &RecoverArgs) -> anyhow::Result<()> {
    let input = args
        .input
        .canonicalize()
        .with_context(|| format!("cannot open {}", args.input.display()))?;
    if let Ok(out) = args.out.canonicalize() {
        anyhow::ensure!(
            out != input,
            "--out {} is the input file; write the recovered file somewhere else",
            args.out.display()
        );
    }
    let report = dexrig_salvage::recover(&args.input, &args.out)
        .with_context(|| format!("recovering {}", args.input.display()))?;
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
