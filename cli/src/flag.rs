//! The range-checked values of `dexrig`'s flags: one function per flag for clap's
//! `value_parser`, all made from one table (whole numbers, then reals), each naming its
//! range and unit in its error.

/// An integer in `lo..=hi`.
fn int(s: &str, lo: usize, hi: usize) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?}: not a whole number ({e})"))?;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v}: use {lo} to {hi}"))
    }
}

/// A finite number in `lo..=hi` (above `lo` when `open`).
fn real(s: &str, lo: f64, hi: f64, open: bool, unit: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?}: not a number ({e})"))?;
    let low_ok = if open { v > lo } else { v >= lo };
    if v.is_finite() && low_ok && v <= hi {
        Ok(v)
    } else if open {
        Err(format!("{v}: use above {lo}, at most {hi}{unit}"))
    } else {
        Err(format!("{v}: use {lo} to {hi}{unit}"))
    }
}

/// One function per range-checked flag, from one table each for whole numbers and reals.
macro_rules! ranged {
    (int { $($(#[doc = $d:expr])* $name:ident: $lo:expr, $hi:expr;)* }
     real { $($(#[doc = $rd:expr])* $rname:ident: $rlo:expr, $rhi:expr, $open:expr, $unit:expr;)* }) => {
        $($(#[doc = $d])* pub fn $name(s: &str) -> Result<usize, String> {
            int(s, $lo, $hi)
        })*
        $($(#[doc = $rd])* pub fn $rname(s: &str) -> Result<f64, String> {
            real(s, $rlo, $rhi, $open, $unit)
        })*
    };
}

ranged! {
    int {
        /// Worker or solver threads: 1–256 (more only cost memory and start-up time).
        threads: 1, 256;
        /// Cameras of the built-in sim rig: 1–8.
        sim_cameras: 1, 8;
        /// Publisher processes of `bench transport`: 1–64.
        publishers: 1, 64;
        /// A camera index: 0–63.
        camera_index: 0, 63;
        /// Busy threads beside a benchmark: 0–64.
        load: 0, 64;
        /// Frames of the offline demo: 1–100000 (about 55 min at 30 fps).
        frames: 1, 100_000;
        /// Frames or slots of a benchmark: 1–10000.
        bench_frames: 1, 10_000;
        /// Trials of a benchmark: 1–10000.
        trials: 1, 10_000;
        /// Timed passes: 1–1000.
        passes: 1, 1000;
        /// LM linearisations: 1–50 (as `[solver] max_passes`).
        iterations: 1, 50;
        /// LM linearisations that may be none: 0–50.
        iterations0: 0, 50;
        /// A point budget: 100–2000000 (as `[solver] max_points`).
        budget_points: 100, 2_000_000;
        /// Points written by `bench points`: 1 to what `bench sdf` reads.
        point_count: 1, crate::points_io::MAX_POINTS;
    }
    real {
        // (name: low, high, low excluded, unit)
        /// A run length: above 0, at most 86400 s.
        seconds: 0.0, 86_400.0, true, " s";
        /// A benchmark's publishing time: above 0, at most 3600 s.
        bench_seconds: 0.0, 3600.0, true, " s";
        /// A time into a recording: 0 to 10^9 s.
        from_s: 0.0, 1e9, false, " s";
        /// A frame rate: 0.1–1000 Hz.
        fps: 0.1, 1000.0, false, " Hz";
        /// The rendered hand's size: 0.8–1.2.
        hand_scale: 0.8, 1.2, false, "";
        /// An association gate: above 0, at most 10 m.
        gate_m: 0.0, 10.0, true, " m";
        /// A distance-grid spacing: 0.0005–0.1 m.
        grid_m: 0.0005, 0.1, false, " m";
        /// A surface shell: 0–1 m.
        shell_m: 0.0, 1.0, false, " m";
        /// A start's translation error: 0–1000 mm.
        init_mm: 0.0, 1000.0, false, " mm";
        /// A start's rotation error: 0–180 deg.
        init_deg: 0.0, 180.0, false, " deg";
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn each_kind_of_range_names_its_bounds() {
        assert_eq!(super::threads("4"), Ok(4));
        assert_eq!(super::threads("0").unwrap_err(), "0: use 1 to 256");
        assert!(super::threads("x")
            .unwrap_err()
            .contains("not a whole number"));
        assert_eq!(super::seconds("2.5"), Ok(2.5));
        assert_eq!(
            super::seconds("0").unwrap_err(),
            "0: use above 0, at most 86400 s"
        );
        assert_eq!(super::fps("1e4").unwrap_err(), "10000: use 0.1 to 1000 Hz");
        assert!(super::hand_scale("NaN").is_err());
    }
}
