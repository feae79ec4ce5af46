//! The frame-set assembler: groups one frame per camera whose capture times lie within half a
//! frame period of the set's first frame. A set goes out when every camera is in it, when a
//! newer frame shows it can no longer fill, or when its deadline (after its first frame
//! arrived) passes; a set that goes out without every camera is partial and says which are
//! missing. A dead camera therefore delays a set by at most the deadline and never blocks the
//! others; a camera that comes back simply joins the next set.
//!
//! Pure and clock-free: times are passed in (CLOCK_MONOTONIC ns).

/// One frame offered to the assembler.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrival<T> {
    /// Camera index in the configuration.
    pub camera: usize,
    /// Capture time (CLOCK_MONOTONIC ns, the frame header's `host_monotonic_ns`).
    pub capture_ns: u64,
    /// When the daemon received it (CLOCK_MONOTONIC ns).
    pub receive_ns: u64,
    /// The frame.
    pub frame: T,
}

/// A finished set.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSet<T> {
    /// Sequence number of the set (counts every set that went out).
    pub sequence: u64,
    /// Per camera, its frame if it made it.
    pub frames: Vec<Option<Arrival<T>>>,
    /// Bit i: camera i is in the set.
    pub present: u64,
    /// Earliest capture time in the set (ns).
    pub capture_ns: u64,
    /// When the set went out (ns).
    pub complete_ns: u64,
}

impl<T> FrameSet<T> {
    /// Every camera contributed.
    pub fn is_complete(&self) -> bool {
        self.frames.iter().all(Option::is_some)
    }

    /// The cameras missing from the set.
    pub fn missing(&self) -> Vec<usize> {
        (0..self.frames.len())
            .filter(|i| self.frames[*i].is_none())
            .collect()
    }
}

/// What happened to an offered frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    /// It joined the open set (or opened one).
    Joined,
    /// It was older than the open set by more than half a period, and was dropped.
    Stale,
}

/// The assembler.
#[derive(Debug)]
pub struct Assembler<T> {
    cameras: usize,
    half_period_ns: u64,
    deadline_ns: u64,
    open: Option<Open<T>>,
    next_sequence: u64,
}

#[derive(Debug)]
struct Open<T> {
    anchor_ns: u64,
    opened_ns: u64,
    frames: Vec<Option<Arrival<T>>>,
}

impl<T> Assembler<T> {
    /// An assembler for `cameras` cameras at `fps`, sending partial sets `deadline_ns` after
    /// their first frame arrived.
    pub fn new(cameras: usize, fps: f64, deadline_ns: u64) -> Self {
        Self {
            cameras,
            half_period_ns: (0.5e9 / fps.max(1e-3)) as u64,
            deadline_ns,
            open: None,
            next_sequence: 0,
        }
    }

    /// Offers a frame; sets that finish because of it are appended to `out`.
    pub fn offer(&mut self, a: Arrival<T>, out: &mut Vec<FrameSet<T>>) -> Offered {
        if a.camera >= self.cameras {
            return Offered::Stale;
        }
        if let Some(open) = &mut self.open {
            let lo = open.anchor_ns.saturating_sub(self.half_period_ns);
            let hi = open.anchor_ns + self.half_period_ns;
            if a.capture_ns < lo {
                return Offered::Stale;
            }
            if a.capture_ns <= hi && open.frames[a.camera].is_none() {
                let cam = a.camera;
                open.frames[cam] = Some(a);
                if open.frames.iter().all(Option::is_some) {
                    let now = open.frames.iter().flatten().map(|f| f.receive_ns).max();
                    self.close(now.unwrap_or(0), out);
                }
                return Offered::Joined;
            }
            // Newer than the set (or a second frame of a camera already in it): the open set
            // can no longer fill.
            let now = a.receive_ns;
            self.close(now, out);
        }
        let mut frames: Vec<Option<Arrival<T>>> = (0..self.cameras).map(|_| None).collect();
        let (anchor, opened) = (a.capture_ns, a.receive_ns);
        let cam = a.camera;
        frames[cam] = Some(a);
        self.open = Some(Open {
            anchor_ns: anchor,
            opened_ns: opened,
            frames,
        });
        if self.cameras == 1 {
            self.close(opened, out);
        }
        Offered::Joined
    }

    /// Sends the open set if its deadline has passed at `now_ns`.
    pub fn poll(&mut self, now_ns: u64, out: &mut Vec<FrameSet<T>>) {
        if let Some(open) = &self.open {
            if now_ns >= open.opened_ns + self.deadline_ns {
                self.close(now_ns, out);
            }
        }
    }

    /// When the open set's deadline passes (ns), if one is open.
    pub fn deadline(&self) -> Option<u64> {
        self.open.as_ref().map(|o| o.opened_ns + self.deadline_ns)
    }

    fn close(&mut self, now_ns: u64, out: &mut Vec<FrameSet<T>>) {
        if let Some(open) = self.open.take() {
            let mut present = 0u64;
            let mut capture = u64::MAX;
            for (i, f) in open.frames.iter().enumerate() {
                if let Some(f) = f {
                    present |= 1 << i;
                    capture = capture.min(f.capture_ns);
                }
            }
            out.push(FrameSet {
                sequence: self.next_sequence,
                frames: open.frames,
                present,
                capture_ns: capture,
                complete_ns: now_ns,
            });
            self.next_sequence += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 33_333_333;

    fn arr(camera: usize, capture_ns: u64, receive_ns: u64) -> Arrival<()> {
        Arrival {
            camera,
            capture_ns,
            receive_ns,
            frame: (),
        }
    }

    #[test]
    fn complete_sets_go_out_when_the_last_camera_arrives() {
        let mut a = Assembler::new(3, 30.0, 20_000_000);
        let mut out = Vec::new();
        for k in 0..4u64 {
            let t = 1_000_000_000 + k * P;
            for c in 0..3 {
                assert_eq!(
                    a.offer(arr(c, t + c as u64 * 1_000_000, t + 5_000_000), &mut out),
                    Offered::Joined
                );
            }
        }
        assert_eq!(out.len(), 4);
        for (k, s) in out.iter().enumerate() {
            assert!(s.is_complete());
            assert_eq!(s.present, 0b111);
            assert_eq!(s.sequence, k as u64);
            assert_eq!(s.capture_ns, 1_000_000_000 + k as u64 * P);
        }
    }

    #[test]
    fn a_dead_camera_gives_partial_sets_at_the_deadline_and_rejoins() {
        let mut a = Assembler::new(3, 30.0, 20_000_000);
        let mut out = Vec::new();
        let t = 1_000_000_000;
        a.offer(arr(0, t, t + 1_000_000), &mut out);
        a.offer(arr(1, t, t + 1_000_000), &mut out);
        a.poll(t + 10_000_000, &mut out);
        assert!(out.is_empty(), "not before the deadline");
        a.poll(t + 21_000_000, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].missing(), vec![2]);
        assert_eq!(out[0].present, 0b011);
        // Camera 2 is back for the next slot.
        let t2 = t + P;
        for c in 0..3 {
            a.offer(arr(c, t2, t2 + 1_000_000), &mut out);
        }
        assert_eq!(out.len(), 2);
        assert!(out[1].is_complete());
    }

    #[test]
    fn a_newer_frame_closes_the_open_set_and_old_frames_are_stale() {
        let mut a = Assembler::new(2, 30.0, 20_000_000);
        let mut out = Vec::new();
        let t = 1_000_000_000;
        a.offer(arr(0, t, t + 1_000), &mut out);
        // Camera 0 again, one period later: the first set cannot fill any more.
        a.offer(arr(0, t + P, t + P + 1_000), &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].missing(), vec![1]);
        // Camera 1's frame for the first slot arrives late: stale.
        assert_eq!(a.offer(arr(1, t, t + P + 2_000), &mut out), Offered::Stale);
        assert_eq!(
            a.offer(arr(1, t + P + 100, t + P + 3_000), &mut out),
            Offered::Joined
        );
        assert_eq!(out.len(), 2);
        assert!(out[1].is_complete());
    }

    #[test]
    fn frames_within_half_a_period_group_and_beyond_it_do_not() {
        let mut a = Assembler::new(2, 30.0, 20_000_000);
        let mut out = Vec::new();
        let t = 1_000_000_000;
        a.offer(arr(0, t, t), &mut out);
        a.offer(arr(1, t + P / 2 + 1_000, t + P / 2 + 1_000), &mut out);
        assert_eq!(out.len(), 1, "beyond half a period: a new set");
        assert_eq!(out[0].present, 0b01);
        a.offer(arr(0, t + P / 2 + 1_000 + P / 3, t + P), &mut out);
        assert_eq!(out.len(), 2, "within half a period: joins");
        assert!(out[1].is_complete());
    }
}
