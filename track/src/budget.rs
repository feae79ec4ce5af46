//! The tracker's control loop: it measures what each frame set cost and sets the work for the
//! next one (the point budget of the fused cloud and the cap on LM passes) so that the tracker
//! keeps up with the frame rate it is given, on a slow or loaded machine too.
//!
//! The goal is latency as well as throughput: from capture to the solved pose, a set should
//! take at most `target_fraction × period` (default 0.8 × 33.3 ms), not counting the
//! assembler's wait for a missing camera. A tracker within it also keeps up, since its own
//! work per set is then less than a period.
//!
//! The cost model is the one the tracker has: the solve costs about `k` ms per point and LM
//! pass; everything else the tracker does per set (merge, downsample, publish, recording) a
//! roughly fixed `overhead` ms; and before the tracker starts on a set, `ingest` ms have
//! passed since capture (transport, back-projection, waiting in the mailbox). All three are
//! exponential averages over about the last five sets (weight [`WEIGHT`]), so the work follows
//! the machine's typical cost, not its worst set: aiming the worst set at the target cost
//! half the points under load in a measured run, for a p99 no better (BENCHMARKS.md). The work
//! for the next set is the most that fits `target_fraction × period − ingest − overhead`: the
//! points first go down to `min_points`, then the passes down to `min_passes`; growing back,
//! passes are restored before points, and the points grow by at most 10 % a set; they shrink at
//! once. Sets are only dropped (by the mailbox, counted) when even the floor does not keep up.
//!
//! Pure: it takes measured milliseconds and never reads a clock, so it is tested on numbers.

/// The bounds and the goal of the control loop (`[solver]` of the daemon's config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BudgetOptions {
    /// Adapt at all; `false` runs every set at `max_points` and `max_passes` (lockstep
    /// replay, benchmarks of a fixed workload).
    pub adaptive: bool,
    /// Fewest points the budget may go down to.
    pub min_points: usize,
    /// Most points (the budget on a machine that keeps up).
    pub max_points: usize,
    /// Fewest LM passes (linearisations) per set.
    pub min_passes: usize,
    /// Most LM passes per set.
    pub max_passes: usize,
    /// The frame period (ms).
    pub period_ms: f64,
    /// The share of the period the tracker aims to use (0–1; default 0.8).
    pub target_fraction: f64,
}

impl BudgetOptions {
    /// The tracker's time goal per set (ms).
    pub fn target_ms(&self) -> f64 {
        self.period_ms * self.target_fraction
    }
}

/// What one set may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Work {
    /// Point budget of the fused cloud.
    pub points: usize,
    /// Cap on LM passes.
    pub passes: usize,
}

/// What one set cost, as the tracker measured it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cost {
    /// The joint solve (ms).
    pub solve_ms: f64,
    /// Points it fitted.
    pub points: usize,
    /// LM passes (linearisations) it ran.
    pub passes: usize,
    /// The tracker's other work on the set (ms), one-off initialisation left out.
    pub overhead_ms: f64,
    /// Capture → the tracker took the set (ms), less the assembler's wait for a missing
    /// camera: the newest frame's arrival, plus the time the set waited in the mailbox.
    pub ingest_ms: f64,
}

/// The control loop's state.
#[derive(Debug, Clone)]
pub struct Budget {
    opts: BudgetOptions,
    work: Work,
    /// Solve cost per point and pass (ms).
    k_ms: Option<f64>,
    /// Per-set cost outside the solve (ms).
    overhead_ms: Option<f64>,
    /// Capture → the tracker starts on the set, less any wait for a missing camera (ms).
    ingest_ms: Option<f64>,
}

/// Weight of a new set's measurement in the control loop's averages.
pub const WEIGHT: f64 = 0.2;

/// Exponential average: the first measurement, then `WEIGHT` of each new one.
fn follow(old: Option<f64>, x: f64) -> f64 {
    match old {
        None => x,
        Some(o) => o + WEIGHT * (x - o),
    }
}

impl Budget {
    /// Starts at the full work (`max_points`, `max_passes`). Bounds are put in order: a
    /// minimum above its maximum is lowered to it.
    pub fn new(mut opts: BudgetOptions) -> Self {
        opts.max_points = opts.max_points.max(1);
        opts.min_points = opts.min_points.clamp(1, opts.max_points);
        opts.max_passes = opts.max_passes.max(1);
        opts.min_passes = opts.min_passes.clamp(1, opts.max_passes);
        Self {
            work: Work {
                points: opts.max_points,
                passes: opts.max_passes,
            },
            opts,
            k_ms: None,
            overhead_ms: None,
            ingest_ms: None,
        }
    }

    /// The bounds in force.
    pub fn options(&self) -> &BudgetOptions {
        &self.opts
    }

    /// The work for the next set.
    pub fn work(&self) -> Work {
        self.work
    }

    /// Whether the next set runs below the full work.
    pub fn adapted(&self) -> bool {
        self.work.points < self.opts.max_points || self.work.passes < self.opts.max_passes
    }

    /// Feeds one set's measurements ([`Cost`]). Non-finite or negative times are ignored.
    pub fn observe(&mut self, c: &Cost) {
        let Cost {
            solve_ms,
            points,
            passes,
            overhead_ms,
            ingest_ms,
        } = *c;
        if !self.opts.adaptive {
            return;
        }
        if overhead_ms.is_finite() && overhead_ms >= 0.0 {
            self.overhead_ms = Some(follow(self.overhead_ms, overhead_ms));
        }
        if ingest_ms.is_finite() && ingest_ms >= 0.0 {
            self.ingest_ms = Some(follow(self.ingest_ms, ingest_ms));
        }
        let units = (points.max(1) * passes.max(1)) as f64;
        if solve_ms.is_finite() && solve_ms >= 0.0 && points > 0 {
            self.k_ms = Some(follow(self.k_ms, solve_ms / units));
        }
        let Some(k) = self.k_ms.filter(|k| *k > 0.0) else {
            return;
        };
        let room =
            self.opts.target_ms() - self.overhead_ms.unwrap_or(0.0) - self.ingest_ms.unwrap_or(0.0);
        // Units of work (points × passes) that fit, planned for the pass cap in full (a solve
        // may stop early, never late).
        let fits = (room / k).max(0.0);
        let o = &self.opts;
        let mut next = Work {
            points: o.max_points,
            passes: o.max_passes,
        };
        if (o.max_points * o.max_passes) as f64 > fits {
            // Fewer points first, keeping the passes…
            let p = (fits / o.max_passes as f64).floor() as usize;
            if p >= o.min_points {
                next.points = p;
            } else {
                // …then fewer passes at the point floor.
                next.points = o.min_points;
                let passes = (fits / o.min_points as f64).floor() as usize;
                next.passes = passes.clamp(o.min_passes, o.max_passes);
            }
        }
        // Shrinking is immediate. Growth is at most 10 % a set, and growth under 2 % is not
        // taken, so the budget does not flicker.
        if next.points > self.work.points {
            if next.points * 50 < self.work.points * 51 && next.passes == self.work.passes {
                next.points = self.work.points;
            } else {
                let cap = self.work.points + (self.work.points / 10).max(1);
                next.points = next.points.min(cap);
            }
        }
        self.work = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> BudgetOptions {
        BudgetOptions {
            adaptive: true,
            min_points: 1500,
            max_points: 6000,
            min_passes: 2,
            max_passes: 4,
            period_ms: 100.0 / 3.0,
            target_fraction: 0.8,
        }
    }

    /// A machine whose solve costs `k` ms per point-pass and `overhead` ms beside it, each
    /// set `ingest` ms old when the tracker takes it; runs `sets` sets and returns capture →
    /// solved per set.
    fn run_with(b: &mut Budget, k: f64, overhead: f64, ingest: f64, sets: usize) -> Vec<f64> {
        let mut costs = Vec::new();
        for _ in 0..sets {
            let w = b.work();
            let solve = k * (w.points * w.passes) as f64;
            costs.push(ingest + solve + overhead);
            b.observe(&Cost {
                solve_ms: solve,
                points: w.points,
                passes: w.passes,
                overhead_ms: overhead,
                ingest_ms: ingest,
            });
        }
        costs
    }

    fn run(b: &mut Budget, k: f64, overhead: f64, sets: usize) -> Vec<f64> {
        run_with(b, k, overhead, 0.0, sets)
    }

    #[test]
    fn a_fast_machine_keeps_the_full_work() {
        let mut b = Budget::new(opts());
        run(&mut b, 0.2e-3, 2.0, 50);
        assert_eq!(
            b.work(),
            Work {
                points: 6000,
                passes: 4
            }
        );
        assert!(!b.adapted());
    }

    #[test]
    fn a_slow_machine_gets_fewer_points_and_meets_the_target() {
        // 24 points·passes at 1 µs is 24 ms, plus 6 ms: 30 ms of a 33 ms period at full work.
        let mut b = Budget::new(opts());
        let costs = run(&mut b, 1e-3, 6.0, 60);
        let w = b.work();
        assert!(w.points < 6000 && w.points >= 1500, "{w:?}");
        assert_eq!(w.passes, 4);
        let last = costs[costs.len() - 1];
        assert!(last <= opts().target_ms() + 1e-9, "{last} ms");
        assert!(last > 0.9 * opts().target_ms(), "{last} ms: too cautious");
        assert!(b.adapted());
    }

    #[test]
    fn time_before_the_tracker_counts_against_the_target() {
        // The same machine as above, but sets are 8 ms old when the tracker takes them.
        let mut quick = Budget::new(opts());
        run(&mut quick, 1e-3, 6.0, 60);
        let mut late = Budget::new(opts());
        let costs = run_with(&mut late, 1e-3, 6.0, 8.0, 60);
        assert!(late.work().points < quick.work().points);
        let last = costs[costs.len() - 1];
        assert!(
            last <= opts().target_ms() + 1e-9,
            "capture → solved {last} ms"
        );
    }

    #[test]
    fn a_noisy_machine_is_run_at_its_typical_cost_not_its_worst() {
        // The solve's cost per unit jitters ±40 % from set to set around 1 µs.
        let mut b = Budget::new(opts());
        let mut costs = Vec::new();
        for i in 0..200 {
            let k = if i % 2 == 0 { 0.6e-3 } else { 1.4e-3 };
            let w = b.work();
            let solve = k * (w.points * w.passes) as f64;
            costs.push(solve + 6.0);
            b.observe(&Cost {
                solve_ms: solve,
                points: w.points,
                passes: w.passes,
                overhead_ms: 6.0,
                ingest_ms: 0.0,
            });
        }
        let tail = &costs[100..];
        let mean = tail.iter().sum::<f64>() / tail.len() as f64;
        let t = opts().target_ms();
        assert!(
            mean <= 1.05 * t && mean >= 0.85 * t,
            "mean {mean} ms, target {t}"
        );
    }

    #[test]
    fn at_the_point_floor_the_passes_go_down_and_never_below_their_floor() {
        let mut b = Budget::new(opts());
        // 1500 points × 4 passes at 3 µs = 18 ms + 10 ms overhead: over 26.7 ms.
        run(&mut b, 3e-3, 10.0, 60);
        let w = b.work();
        assert_eq!(w.points, 1500);
        assert_eq!(w.passes, 3, "{w:?}");
        // Hopeless: the floor holds.
        run(&mut b, 1.0, 50.0, 20);
        assert_eq!(
            b.work(),
            Work {
                points: 1500,
                passes: 2
            }
        );
    }

    #[test]
    fn load_that_goes_away_gives_the_work_back_passes_first_and_gradually() {
        let mut b = Budget::new(opts());
        run(&mut b, 3e-3, 10.0, 40);
        assert_eq!(b.work().points, 1500);
        let mut seen = Vec::new();
        for _ in 0..200 {
            run(&mut b, 0.2e-3, 2.0, 1);
            seen.push(b.work());
        }
        assert_eq!(
            b.work(),
            Work {
                points: 6000,
                passes: 4
            }
        );
        // Never more than 10 % growth of the points from one set to the next.
        for w in seen.windows(2) {
            assert!(w[1].points <= w[0].points + w[0].points / 10 + 1, "{w:?}");
        }
        // The passes came back before the points left the floor.
        let first_up = seen.iter().position(|w| w.points > 1500).unwrap_or(0);
        assert_eq!(seen[first_up].passes, 4);
    }

    #[test]
    fn not_adaptive_never_changes_and_bad_numbers_are_ignored() {
        let mut b = Budget::new(BudgetOptions {
            adaptive: false,
            ..opts()
        });
        run(&mut b, 1.0, 100.0, 10);
        assert_eq!(b.work().points, 6000);
        let mut a = Budget::new(opts());
        let bad = |solve_ms, points, passes, x| Cost {
            solve_ms,
            points,
            passes,
            overhead_ms: x,
            ingest_ms: x,
        };
        a.observe(&bad(f64::NAN, 6000, 4, f64::INFINITY));
        a.observe(&bad(-1.0, 0, 0, -3.0));
        assert_eq!(a.work().points, 6000);
        // Bounds out of order are put in order.
        let c = Budget::new(BudgetOptions {
            min_points: 9000,
            min_passes: 7,
            ..opts()
        });
        assert_eq!(c.options().min_points, 6000);
        assert_eq!(c.options().min_passes, 4);
    }
}
