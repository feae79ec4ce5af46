//! `dexrig eval --plot out.png`: error over time per model (ADD-S of each object and the hand's
//! MPJPE, mm, against the frame slot) and the hand's PCK curve (0–50 mm), drawn with
//! `plotters` into a PNG. Text needs a TrueType font: `$DEXRIG_FONT`, else DejaVu Sans or
//! Liberation Sans where Debian installs them; without one the plot is drawn without text
//! (and a warning says so).
//!
//! **The file** follows `dexrig_files`' output rule: an existing file is replaced only with
//! `--force`; an input of the evaluation (the fitted recording, `--truth`, `--models-info`)
//! never, nor a device, FIFO or folder; the PNG is drawn in memory, encoded into a temporary
//! file beside it and renamed once complete.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

use crate::eval::{EvalArgs, EvalReport};

/// The plot's size (px).
const SIZE: (u32, u32) = (1400, 520);

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a font for the "sans-serif" family; whether one was found.
fn register_font() -> bool {
    let mut paths: Vec<std::path::PathBuf> = Vec::new();
    if let Some(p) = std::env::var_os("DEXRIG_FONT") {
        paths.push(p.into());
    }
    paths.extend(FONT_PATHS.iter().map(std::path::PathBuf::from));
    for p in paths {
        if let Ok(bytes) = std::fs::read(&p) {
            // The font must live as long as the process: leaked once per run.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    false
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The output rule of `--plot` for these arguments: `--force`, and the files the evaluation
/// reads as inputs.
pub fn check(out: &Path, a: &EvalArgs) -> anyhow::Result<()> {
    let inputs = inputs(a);
    dexrig_files::check_output(out, &rule(a, &inputs))?;
    Ok(())
}

fn inputs(a: &EvalArgs) -> Vec<&Path> {
    std::iter::once(a.recording.as_path())
        .chain(a.truth.as_deref())
        .chain(a.models_info.as_deref())
        .collect()
}

fn rule<'a>(a: &EvalArgs, inputs: &'a [&'a Path]) -> dexrig_files::OutputRule<'a> {
    dexrig_files::OutputRule {
        force: a.force,
        inputs,
        what: "--plot",
    }
}

/// Writes the plot of `r` to `out` by the output rule of `a` ([`check`]).
///
/// # Errors
/// `out` may not be written (it exists without `--force`, it is an input, a device, FIFO
/// or folder, its folder is missing), or the PNG cannot be drawn or written (named).
pub fn plot(r: &EvalReport, out: &Path, a: &EvalArgs) -> anyhow::Result<()> {
    let inputs = inputs(a);
    let mut file = dexrig_files::OutputFile::create(out, &rule(a, &inputs))?;
    let mut rgb = vec![0u8; SIZE.0 as usize * SIZE.1 as usize * 3];
    draw(r, &mut rgb).with_context(|| format!("{}: cannot draw the plot", out.display()))?;
    let name = out.display().to_string();
    let png_err = |e: png::EncodingError| anyhow::anyhow!("{name}: cannot write the plot: {e}");
    {
        let mut buffered = std::io::BufWriter::new(file.file());
        let mut enc = png::Encoder::new(&mut buffered, SIZE.0, SIZE.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(png_err)?;
        w.write_image_data(&rgb).map_err(png_err)?;
        w.finish().map_err(png_err)?;
        buffered
            .flush()
            .with_context(|| format!("{name}: cannot write the plot"))?;
    }
    file.commit()?;
    Ok(())
}

/// Draws the plot into `rgb` (SIZE, 8-bit RGB).
fn draw(r: &EvalReport, rgb: &mut [u8]) -> anyhow::Result<()> {
    let text = register_font();
    if !text {
        eprintln!(
            "dexrig eval --plot: no TrueType font found (set DEXRIG_FONT=FILE.ttf): the plot has no labels"
        );
    }
    let mut draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::with_buffer(rgb, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(900);
        let mut series: Vec<(String, Vec<(f64, f64)>)> = r
            .series
            .objects
            .iter()
            .map(|(n, v)| {
                (
                    format!("{n} ADD-S"),
                    v.iter().map(|(s, e)| (*s as f64, *e)).collect(),
                )
            })
            .collect();
        if !r.series.hand.is_empty() {
            series.push((
                "hand MPJPE".into(),
                r.series.hand.iter().map(|(s, e)| (*s as f64, *e)).collect(),
            ));
        }
        let finite = series
            .iter()
            .flat_map(|(_, v)| v.iter())
            .filter(|(_, e)| e.is_finite());
        let (mut x0, mut x1, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, 1.0f64);
        for (x, y) in finite {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            y1 = y1.max(*y);
        }
        if !x0.is_finite() {
            (x0, x1) = (0.0, 1.0);
        }
        let mut b = ChartBuilder::on(&left);
        b.margin(12);
        if text {
            b.caption("error over time (mm)", ("sans-serif", 20))
                .x_label_area_size(36)
                .y_label_area_size(56);
        }
        let mut chart = b.build_cartesian_2d(x0..x1.max(x0 + 1.0), 0.0..y1 * 1.05)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("frame slot").y_desc("mm");
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw()?;
        for (i, (name, v)) in series.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            let s = chart.draw_series(LineSeries::new(
                v.iter().copied().filter(|(_, e)| e.is_finite()),
                c.stroke_width(2),
            ))?;
            if text {
                s.label(name.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c));
            }
        }
        if text && !series.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        let mut b = ChartBuilder::on(&right);
        b.margin(12);
        if text {
            b.caption("hand PCK (absolute)", ("sans-serif", 20))
                .x_label_area_size(36)
                .y_label_area_size(48);
        }
        let mut chart = b.build_cartesian_2d(0.0..50.0, 0.0..1.0)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("threshold (mm)").y_desc("fraction");
        } else {
            mesh.disable_x_axis().disable_y_axis();
        }
        mesh.draw()?;
        chart.draw_series(LineSeries::new(
            r.series.pck.iter().copied(),
            COLOURS[3].stroke_width(2),
        ))?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Runs `dexrig eval` (here, not in [`crate::eval`], which this module builds on): a `--plot`
/// output is refused before the evaluation (and removed, unfinished, on SIGINT, SIGTERM or
/// SIGHUP), drawn after it; the report, as JSON with `--json`.
///
/// # Errors
/// As [`check`], [`crate::eval::run`] and [`plot`].
pub fn command(a: EvalArgs) -> anyhow::Result<std::process::ExitCode> {
    if let Some(p) = &a.plot {
        // Refused before the evaluation, not after it.
        check(p, &a)?;
        crate::cmd::remove_outputs_on_stop("eval")?;
    }
    let r = crate::eval::run(&a)?;
    if let Some(p) = &a.plot {
        plot(&r, p, &a)?;
    }
    crate::cmd::report(&r, a.json, crate::eval::print)?;
    Ok(std::process::ExitCode::SUCCESS)
}
