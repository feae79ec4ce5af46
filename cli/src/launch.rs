//! Launches a simulated rig as real processes: `dexrig-fitd` and one `dexrig-capture --source
//! sim` per camera, all under one rig id (service prefix) so runs never see each other. Used
//! by `dexrig demo`, `dexrig bench latency` and the end-to-end tests. Every child is killed
//! when the [`RigRun`] is dropped, so a failure leaves no process holding shared memory.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use dexrig_track::stats::Summary;

/// The signals tests send to the rig's processes ([`signal`], [`RigRun::signal_daemon`]).
pub use rustix::process::Signal;

/// What to launch.
#[derive(Debug, Clone)]
pub struct RigSpec {
    /// Folder holding `dexrig-capture` and `dexrig-fitd`.
    pub bin_dir: PathBuf,
    /// Rig id (service prefix), unique per run.
    pub rig: String,
    /// Cameras (1–8) of the built-in sim rig.
    pub cameras: usize,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Working folder: the config, the summary, the process logs.
    pub work_dir: PathBuf,
    /// The recording (`None`: no recording).
    pub mcap: Option<PathBuf>,
    /// Capture processes publish frames rendered once ahead (`--prerender`) instead of
    /// rendering live.
    pub prerender: bool,
    /// Extra TOML appended to the daemon's config (e.g. `[logging]` settings).
    pub extra_config: String,
    /// The daemon's `logging.depth_every` when recording.
    pub depth_every: u32,
    /// Start the models from the truth service.
    pub init_from_truth: bool,
    /// Record the truth service as `/truth/poses` without fitting from it
    /// (`dexrig-fitd --record-truth`), so the recording can be scored by `dexrig eval`.
    pub record_truth: bool,
    /// Hold the scripted grasp at this scene time (s): a static scene
    /// (`dexrig-capture --hold-at`). `None`: the 10 s grasp loop.
    pub hold_at_s: Option<f64>,
    /// What the sim cameras render (hand model, size, side, objects).
    pub scene: dexrig_capture::sim::SceneSpec,
    /// How the sim places its table objects (`dexrig-capture --objects-pose`; default
    /// upright, the scene as always).
    pub objects_pose: dexrig_capture::sim::ObjectsPose,
    /// The placement seed (`dexrig-capture --seed`, which also seeds the cameras' noise),
    /// passed only when `objects_pose` is not upright, so an upright rig's frames stay as they
    /// were (the capture's own default noise seed).
    pub seed: u64,
    /// The `[hand]` lines of the daemon's config: the model the tracker fits.
    pub tracker_hand: String,
    /// Extra command-line arguments of `dexrig-fitd`.
    pub daemon_args: Vec<String>,
    /// A command the daemon is started through (its path and arguments follow), e.g.
    /// `["bash", "-c", "ulimit -f 4096; exec \"$0\" \"$@\""]`; empty: started directly.
    pub daemon_wrapper: Vec<String>,
}

impl RigSpec {
    /// The default simulated rig: 8 pre-rendering cameras at 30 fps, binaries next to this
    /// executable, rig id `<name><pid>`, models started from truth, nothing extra configured.
    ///
    /// # Errors
    /// The binaries cannot be found ([`find_bin_dir`]).
    pub fn sim(name: &str, work_dir: PathBuf, mcap: Option<PathBuf>) -> anyhow::Result<Self> {
        Ok(Self {
            bin_dir: find_bin_dir()?,
            rig: format!("{name}{}", std::process::id()),
            cameras: 8,
            fps: 30.0,
            work_dir,
            mcap,
            prerender: true,
            extra_config: String::new(),
            depth_every: 3,
            init_from_truth: true,
            record_truth: false,
            hold_at_s: None,
            scene: dexrig_capture::sim::SceneSpec::default(),
            objects_pose: dexrig_capture::sim::ObjectsPose::Upright,
            seed: 0,
            tracker_hand: "side = \"right\"\nmodel = \"builtin\"\n".into(),
            daemon_args: Vec::new(),
            daemon_wrapper: Vec::new(),
        })
    }
}

/// Subscribers on rig `rig`'s truth service (`dexrig/sim/truth`), counted by iceoryx2. The
/// daemon subscribes only with `--init-from-truth` or `--record-truth`.
///
/// # Errors
/// The node or service cannot be opened (named).
pub fn truth_subscribers(rig: &str) -> anyhow::Result<usize> {
    use iceoryx2::prelude::*;
    use iceoryx2::service::port_factory::PortFactory;
    let name = dexrig_ipc_schema::ServiceNames::new(rig).truth();
    let node =
        dexrig_ipc_schema::create_node("truth check: create node", SignalHandlingMode::Disabled)?;
    let svc = dexrig_ipc_schema::open_truth_service(&node, &name)?;
    Ok(svc.dynamic_config().number_of_subscribers())
}

/// The iceoryx2 nodes on this host created by process `pid`: (alive, dead). A process
/// killed with SIGKILL leaves its nodes dead until some process cleans them up.
///
/// # Errors
/// The node list cannot be read.
pub fn nodes_of_pid(pid: u32) -> anyhow::Result<(usize, usize)> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let (mut alive, mut dead) = (0, 0);
    let of = |id: &iceoryx2::identifiers::UniqueNodeId| {
        id.pid::<ipc::Service>()
            .is_ok_and(|p| i64::from(p.value()) == i64::from(pid))
    };
    // The rig's own iceoryx2 config (`create_node`'s), not iceoryx2's global default.
    let (config, _) = dexrig_ipc_schema::iceoryx2_config()?;
    Node::<ipc::Service>::list(&config, |state| {
        match &state {
            NodeState::Alive(v) if of(v.id()) => alive += 1,
            NodeState::Dead(v) if of(v.id()) => dead += 1,
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing the iceoryx2 nodes: {e:?}"))?;
    Ok((alive, dead))
}

/// A running rig.
pub struct RigRun {
    spec: RigSpec,
    daemon: Option<Child>,
    cameras: Vec<Option<Child>>,
    epoch_ns: u64,
    summary_path: PathBuf,
}

impl Drop for RigRun {
    fn drop(&mut self) {
        for c in self.cameras.iter_mut().flatten() {
            let _ = c.kill();
            let _ = c.wait();
        }
        if let Some(d) = &mut self.daemon {
            let _ = d.kill();
            let _ = d.wait();
        }
    }
}

/// The folder of the running executable's siblings (`target/release` for cargo builds).
///
/// # Errors
/// When it cannot be found or the binaries are not there (with the build command to run).
pub fn find_bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let mut candidates = Vec::new();
    if let Some(d) = exe.parent() {
        candidates.push(d.to_path_buf());
        // Test executables live in target/<profile>/deps.
        if let Some(p) = d.parent() {
            candidates.push(p.to_path_buf());
        }
    }
    for c in &candidates {
        if c.join("dexrig-capture").is_file() && c.join("dexrig-fitd").is_file() {
            return Ok(c.clone());
        }
    }
    anyhow::bail!(
        "dexrig-capture and dexrig-fitd are not next to {} (looked in {:?}); build them with \
         `cargo build --release --workspace --bins`",
        exe.display(),
        candidates
    )
}

/// Sends `sig` to the child (nothing if it is gone).
pub fn signal(child: &Child, sig: rustix::process::Signal) {
    if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
        let _ = rustix::process::kill_process(pid, sig);
    }
}

/// The child's exit status once it exits, or `None` after `timeout`.
pub fn wait_timeout(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        if t.elapsed() > timeout {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The rig's pose messages as a downstream consumer sees them: an iceoryx2 subscriber on
/// `[<rig>/]dexrig/fit/poses`. Tests wait on what the daemon reports it did (sets fitted,
/// cameras present), never on a wall-clock rate. The subscriber's queue drops its oldest
/// message when full, so what a watch counts is a lower bound of what was published.
pub struct PoseWatch {
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
    sub: iceoryx2::port::subscriber::Subscriber<
        iceoryx2::prelude::ipc::Service,
        dexrig_ipc_schema::PoseMessage,
        (),
    >,
    /// Pose messages received so far.
    pub seen: u64,
}

impl PoseWatch {
    /// Subscribes to the poses of rig `rig`.
    ///
    /// # Errors
    /// The iceoryx2 node or subscriber cannot be created (the error names the service).
    pub fn new(rig: &str) -> anyhow::Result<Self> {
        use iceoryx2::prelude::*;
        let name = dexrig_ipc_schema::ServiceNames::new(rig).poses();
        let node = dexrig_ipc_schema::create_node(
            "pose watch: create node",
            SignalHandlingMode::Disabled,
        )?;
        let svc = dexrig_ipc_schema::open_pose_service(&node, &name)?;
        let sub = svc
            .subscriber_builder()
            .create()
            .map_err(dexrig_ipc_schema::iox(format!(
                "pose watch: subscribe to {name}"
            )))?;
        Ok(Self {
            _node: node,
            sub,
            seen: 0,
        })
    }

    /// Takes every pose message received so far; returns [`PoseWatch::seen`].
    ///
    /// # Errors
    /// The subscriber failed.
    pub fn poll(&mut self) -> anyhow::Result<u64> {
        self.drain(&mut |_| false)?;
        Ok(self.seen)
    }

    /// Hands every pose message received now to `on_pose`; returns true as soon as it does.
    fn drain(
        &mut self,
        on_pose: &mut dyn FnMut(&dexrig_ipc_schema::PoseMessage) -> bool,
    ) -> anyhow::Result<bool> {
        loop {
            match self.sub.receive() {
                Ok(Some(s)) => {
                    self.seen += 1;
                    if on_pose(s.payload()) {
                        return Ok(true);
                    }
                }
                Ok(None) => return Ok(false),
                Err(e) => anyhow::bail!("pose watch: receive: {e:?}"),
            }
        }
    }
}

/// The daemon's summary `s` made to name `to` wherever it names the recording `from`
/// (`mcap_path`, `mcap_paths`): the temporary file it recorded into, renamed into place.
pub fn rename_recording(s: &mut Summary, from: &str, to: &str) {
    for p in s
        .mcap_paths
        .iter_mut()
        .chain(std::iter::once(&mut s.mcap_path))
    {
        if *p == from {
            to.clone_into(p);
        }
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `mono_ns`.
pub fn sleep_until_monotonic(mono_ns: u64) {
    loop {
        let now = dexrig_capture::clock::monotonic_ns();
        if now >= mono_ns {
            return;
        }
        std::thread::sleep(Duration::from_nanos((mono_ns - now).min(100_000_000)));
    }
}

/// The `[[object]]` tables for the objects of `scene`, as the sim renders them: the YCB scans
/// from the data folder (by absolute path), or the built-in shapes standing in for them.
pub fn object_config(scene: &dexrig_capture::sim::SceneSpec) -> String {
    use dexrig_capture::sim::{data_dir, SimObjects, SIM_YCB_OBJECTS};
    match scene.objects {
        SimObjects::Builtin => {
            "[[object]]\nname = \"can\"\nbuiltin = \"cylinder\"\nycb_id = 1\n\n".into()
        }
        SimObjects::Ycb => {
            let dir = data_dir();
            let mut out = String::new();
            for ((name, _, _, _, shape), id) in SIM_YCB_OBJECTS.iter().zip([1, 2, 15]) {
                let path = dir
                    .as_ref()
                    .map(|d| d.join("ycb").join(format!("{name}.obj")));
                let source = match path.filter(|p| p.is_file()) {
                    Some(p) => {
                        let abs = std::fs::canonicalize(&p).unwrap_or(p);
                        format!("mesh = {:?}", abs.display().to_string())
                    }
                    None => format!("builtin = {shape:?}"),
                };
                out.push_str(&format!(
                    "[[object]]\nname = {name:?}\n{source}\nycb_id = {id}\n\n"
                ));
            }
            out
        }
    }
}

/// The capture flags that make a sim camera render `scene`.
pub fn scene_args(scene: &dexrig_capture::sim::SceneSpec) -> Vec<String> {
    use dexrig_capture::sim::SimObjects;
    let mut args = vec![
        "--hand-model".into(),
        scene.hand.name().into(),
        "--hand-scale".into(),
        scene.hand_scale.to_string(),
        "--side".into(),
        if scene.side == dexrig_fit::hand::Side::Left {
            "left".into()
        } else {
            "right".into()
        },
        "--objects".into(),
        match scene.objects {
            SimObjects::Builtin => "builtin".into(),
            SimObjects::Ycb => "ycb".into(),
        },
    ];
    if scene.hand_leaves {
        args.push("--hand-leaves".into());
    }
    args
}

/// The capture flags that place the sim's table objects: none when upright (the default),
/// else `--objects-pose MODE --seed N`.
pub fn placement_args(mode: dexrig_capture::sim::ObjectsPose, seed: u64) -> Vec<String> {
    if mode == dexrig_capture::sim::ObjectsPose::Upright {
        return Vec::new();
    }
    vec![
        "--objects-pose".into(),
        mode.name().into(),
        "--seed".into(),
        seed.to_string(),
    ]
}

/// The daemon configuration of the simulated demo rig.
pub fn sim_config(spec: &RigSpec) -> String {
    let logging = match &spec.mcap {
        Some(p) => {
            let dir = p
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            let name = p
                .file_name()
                .map_or("demo.mcap".into(), |n| n.to_string_lossy().into_owned());
            format!(
                "[logging]\ndir = {:?}\nfile = {:?}\ndepth_every = {}\n",
                dir.display().to_string(),
                name,
                spec.depth_every
            )
        }
        None => "[logging]\nenabled = false\n".into(),
    };
    format!(
        "# dexrig demo: the built-in simulated rig.\n[services]\nrig = {:?}\n\n[cameras]\nsim = {}\nfps = {}\n\n\
         {}[hand]\n{}\n\
         # The sim's grasp loop jumps back to its start every 10 s: start again from truth\n\
         # after 2 lost sets rather than 5.\n[solver]\nreinit_after = 2\n\n{logging}{}\n",
        spec.rig,
        spec.cameras,
        spec.fps,
        object_config(&spec.scene),
        spec.tracker_hand,
        spec.extra_config
    )
}

impl RigRun {
    /// Starts the daemon, waits until it is ready, starts the cameras, waits until every camera
    /// is ready (pre-rendered), then gives them one slot clock epoch (slot 0 = the start of the
    /// scripted grasp, `lead` from then) through an epoch file.
    ///
    /// # Errors
    /// A missing binary, a daemon that exits at start (its log is quoted), or a spawn failure.
    pub fn start(spec: RigSpec, lead: Duration) -> anyhow::Result<Self> {
        let mut run = Self::prepare(spec)?;
        run.spawn_daemon()?;
        run.start_cameras()?;
        run.wait_cameras_ready()?;
        run.write_epoch(lead)?;
        Ok(run)
    }

    /// As [`RigRun::start`], in the other order: the cameras first (ready and given their
    /// epoch, so they publish to no one), then the daemon.
    ///
    /// # Errors
    /// As [`RigRun::start`].
    pub fn start_cameras_first(spec: RigSpec, lead: Duration) -> anyhow::Result<Self> {
        let mut run = Self::prepare(spec)?;
        run.start_cameras()?;
        run.wait_cameras_ready()?;
        run.write_epoch(lead)?;
        run.spawn_daemon()?;
        Ok(run)
    }

    /// The working folder, the configuration, no process yet.
    fn prepare(spec: RigSpec) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&spec.work_dir)?;
        std::fs::write(spec.work_dir.join("fitd.toml"), sim_config(&spec))?;
        let summary_path = spec.work_dir.join("summary.json");
        let _ = std::fs::remove_file(&summary_path);
        let _ = std::fs::remove_file(spec.work_dir.join("epoch"));
        let _ = std::fs::remove_file(spec.work_dir.join("fitd.log"));
        for i in 0..spec.cameras {
            let _ = std::fs::remove_file(spec.work_dir.join(format!("capture{i}.log")));
        }
        Ok(Self {
            epoch_ns: 0,
            cameras: (0..spec.cameras).map(|_| None).collect(),
            daemon: None,
            summary_path,
            spec,
        })
    }

    /// Starts `dexrig-fitd` (its log appended to `fitd.log`) and waits until it logs READY
    /// (once its services are open and its models built); returns the time from the spawn
    /// to that line.
    ///
    /// # Errors
    /// A daemon is already running, the spawn failed, it exited at start (its log is quoted)
    /// or was not ready within 30 s.
    pub fn spawn_daemon(&mut self) -> anyhow::Result<Duration> {
        if self.daemon.is_some() {
            anyhow::bail!("dexrig-fitd is already running");
        }
        let log_path = self.spec.work_dir.join("fitd.log");
        let offset = std::fs::metadata(&log_path).map_or(0, |m| m.len() as usize);
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)?;
        let bin = self.spec.bin_dir.join("dexrig-fitd");
        let mut cmd = match self.spec.daemon_wrapper.split_first() {
            Some((w, rest)) => {
                let mut c = Command::new(w);
                c.args(rest).arg(&bin);
                c
            }
            None => Command::new(&bin),
        };
        cmd.arg("--config")
            .arg(self.spec.work_dir.join("fitd.toml"))
            .arg("--summary-json")
            .arg(&self.summary_path)
            .args(&self.spec.daemon_args)
            .stdout(Stdio::null())
            .stderr(log);
        // A daemon whose launcher dies (even by SIGKILL) finishes its recording and stops
        // instead of running on (the wrapper, if any, execs the daemon: same pid, same parent).
        if !self.spec.daemon_args.iter().any(|a| a == "--parent-pid") {
            cmd.args(["--parent-pid", &std::process::id().to_string()]);
        }
        if self.spec.init_from_truth {
            cmd.arg("--init-from-truth");
        }
        if self.spec.record_truth {
            cmd.arg("--record-truth");
        }
        let t = Instant::now();
        let daemon = cmd
            .spawn()
            .map_err(|e| anyhow::anyhow!("{}: {e}", bin.display()))?;
        self.daemon = Some(daemon);
        // Ready: the daemon logs READY once its services are open.
        loop {
            let all = std::fs::read_to_string(&log_path).unwrap_or_default();
            let text = all.get(offset..).unwrap_or_default();
            if text.contains("READY") {
                return Ok(t.elapsed());
            }
            if let Some(d) = &mut self.daemon {
                if let Ok(Some(s)) = d.try_wait() {
                    self.daemon = None;
                    anyhow::bail!("dexrig-fitd exited at start ({s}):\n{text}");
                }
            }
            if t.elapsed() > Duration::from_secs(30) {
                anyhow::bail!("dexrig-fitd not ready after 30 s:\n{text}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn start_cameras(&mut self) -> anyhow::Result<()> {
        for i in 0..self.spec.cameras {
            self.start_camera(i)?;
        }
        Ok(())
    }

    /// Waits until every camera is ready (pre-rendered, waiting for the epoch).
    fn wait_cameras_ready(&mut self) -> anyhow::Result<()> {
        let t = Instant::now();
        loop {
            let ready = (0..self.spec.cameras)
                .filter(|i| {
                    std::fs::read_to_string(self.spec.work_dir.join(format!("capture{i}.log")))
                        .is_ok_and(|t| t.contains("waiting for the epoch"))
                })
                .count();
            if ready == self.spec.cameras {
                return Ok(());
            }
            for (i, c) in self.cameras.iter_mut().enumerate() {
                if let Some(c) = c {
                    if let Ok(Some(s)) = c.try_wait() {
                        let log = self.spec.work_dir.join(format!("capture{i}.log"));
                        anyhow::bail!(
                            "dexrig-capture camera {i} exited at start ({s}):\n{}",
                            std::fs::read_to_string(log).unwrap_or_default()
                        );
                    }
                }
            }
            if t.elapsed() > Duration::from_secs(300) {
                anyhow::bail!(
                    "only {ready} of {} cameras ready after 300 s",
                    self.spec.cameras
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Gives the cameras their slot clock epoch, `lead` from now.
    fn write_epoch(&mut self, lead: Duration) -> anyhow::Result<()> {
        self.epoch_ns = dexrig_capture::clock::monotonic_ns() + lead.as_nanos() as u64;
        let tmp = self.spec.work_dir.join("epoch.tmp");
        std::fs::write(&tmp, format!("{}\n", self.epoch_ns))?;
        std::fs::rename(&tmp, self.epoch_file())?;
        Ok(())
    }

    fn epoch_file(&self) -> PathBuf {
        self.spec.work_dir.join("epoch")
    }

    /// The shared slot clock's epoch (CLOCK_MONOTONIC ns).
    pub fn epoch_ns(&self) -> u64 {
        self.epoch_ns
    }

    /// (Re)starts camera `i`.
    ///
    /// # Errors
    /// A spawn failure.
    pub fn start_camera(&mut self, i: usize) -> anyhow::Result<()> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.spec.work_dir.join(format!("capture{i}.log")))?;
        let mut cmd = Command::new(self.spec.bin_dir.join("dexrig-capture"));
        cmd.args([
            "--source",
            "sim",
            "--camera",
            &i.to_string(),
            "--rig",
            &self.spec.rig,
        ])
        .args(["--fps", &self.spec.fps.to_string()])
        .arg("--epoch-file")
        .arg(self.epoch_file())
        // A camera whose launcher dies (even by SIGKILL) stops instead of running on.
        .args(["--parent-pid", &std::process::id().to_string()])
        .stdout(Stdio::null())
        .stderr(log);
        if i == 0 {
            cmd.arg("--publish-truth");
        }
        if self.spec.prerender {
            cmd.arg("--prerender");
        }
        if let Some(t) = self.spec.hold_at_s {
            cmd.args(["--hold-at", &t.to_string()]);
        }
        cmd.args(scene_args(&self.spec.scene));
        cmd.args(placement_args(self.spec.objects_pose, self.spec.seed));
        let child = cmd.spawn().map_err(|e| {
            anyhow::anyhow!(
                "{}: {e}",
                self.spec.bin_dir.join("dexrig-capture").display()
            )
        })?;
        if let Some(slot) = self.cameras.get_mut(i) {
            if let Some(mut old) = slot.replace(child) {
                let _ = old.kill();
                let _ = old.wait();
            }
        }
        Ok(())
    }

    /// Kills camera `i` with SIGKILL (a crash, not a clean stop).
    pub fn kill_camera(&mut self, i: usize) {
        if let Some(Some(mut c)) = self.cameras.get_mut(i).map(Option::take) {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Sends `sig` to the daemon (nothing if it is not running).
    pub fn signal_daemon(&self, sig: rustix::process::Signal) {
        if let Some(d) = &self.daemon {
            signal(d, sig);
        }
    }

    /// The frame period (ns) of the cameras' slot clock.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.spec.fps.max(0.1)).round() as u64
    }

    /// The slot due now on the cameras' slot clock (0 before the epoch).
    pub fn slot_now(&self) -> u64 {
        dexrig_capture::clock::monotonic_ns().saturating_sub(self.epoch_ns) / self.period_ns()
    }

    /// The daemon's log so far (`fitd.log`: every daemon started in this run).
    pub fn daemon_log(&self) -> String {
        std::fs::read_to_string(self.spec.work_dir.join("fitd.log")).unwrap_or_default()
    }

    /// Camera `i`'s log so far (`capture<i>.log`).
    pub fn camera_log(&self, i: usize) -> String {
        std::fs::read_to_string(self.spec.work_dir.join(format!("capture{i}.log")))
            .unwrap_or_default()
    }

    /// Kills the daemon with SIGKILL (a crash: no chance to finalise its recording).
    pub fn kill_daemon(&mut self) {
        if let Some(mut d) = self.daemon.take() {
            let _ = d.kill();
            let _ = d.wait();
        }
    }

    /// A watch on this rig's pose messages ([`PoseWatch`]); make it before waiting on it.
    ///
    /// # Errors
    /// As [`PoseWatch::new`].
    pub fn watch_poses(&self) -> anyhow::Result<PoseWatch> {
        PoseWatch::new(&self.spec.rig)
    }

    /// Waits until `on_pose`, given each pose message the daemon publishes, returns true.
    /// Fails, naming `what` and quoting the daemon's log, when the daemon exits or after
    /// `timeout` (generous: a condition, not a speed, is waited for).
    ///
    /// # Errors
    /// The daemon exited, the timeout passed, or the watch failed.
    pub fn wait_for_poses(
        &mut self,
        watch: &mut PoseWatch,
        what: &str,
        timeout: Duration,
        mut on_pose: impl FnMut(&dexrig_ipc_schema::PoseMessage) -> bool,
    ) -> anyhow::Result<()> {
        let t = Instant::now();
        let log =
            || std::fs::read_to_string(self.spec.work_dir.join("fitd.log")).unwrap_or_default();
        loop {
            if watch.drain(&mut on_pose)? {
                return Ok(());
            }
            if let Some(d) = &mut self.daemon {
                if let Ok(Some(s)) = d.try_wait() {
                    anyhow::bail!("waiting for {what}: dexrig-fitd exited ({s}):\n{}", log());
                }
            }
            if t.elapsed() > timeout {
                anyhow::bail!(
                    "waiting for {what}: not reached after {:.0} s ({} pose messages seen); daemon log:\n{}",
                    timeout.as_secs_f64(),
                    watch.seen,
                    log()
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The rig id (service prefix).
    pub fn rig(&self) -> &str {
        &self.spec.rig
    }

    /// Camera `i`'s bit in the pose messages' `cameras_present` (config order = camera index
    /// of the sim rig).
    pub fn camera_bit(i: usize) -> u64 {
        1u64 << i
    }

    /// Process ids: the daemon's, then the cameras' (0 where not running).
    pub fn pids(&self) -> (u32, Vec<u32>) {
        (
            self.daemon.as_ref().map_or(0, Child::id),
            self.cameras
                .iter()
                .map(|c| c.as_ref().map_or(0, Child::id))
                .collect(),
        )
    }

    /// Stops the daemon with SIGTERM (it finalises its recording and writes the summary),
    /// then the cameras, and returns the daemon's summary.
    ///
    /// # Errors
    /// The daemon failed, did not stop within 30 s, or wrote no summary.
    pub fn stop(mut self) -> anyhow::Result<Summary> {
        let log_path = self.spec.work_dir.join("fitd.log");
        if let Some(mut d) = self.daemon.take() {
            signal(&d, rustix::process::Signal::TERM);
            match wait_timeout(&mut d, Duration::from_secs(30)) {
                Some(s) if s.success() => {}
                Some(s) => anyhow::bail!(
                    "dexrig-fitd failed ({s}):\n{}",
                    std::fs::read_to_string(&log_path).unwrap_or_default()
                ),
                None => {
                    let _ = d.kill();
                    anyhow::bail!("dexrig-fitd did not stop within 30 s of SIGTERM");
                }
            }
        }
        for c in self.cameras.iter_mut().flatten() {
            signal(c, rustix::process::Signal::TERM);
        }
        for c in self.cameras.iter_mut() {
            if let Some(mut ch) = c.take() {
                if wait_timeout(&mut ch, Duration::from_secs(10)).is_none() {
                    let _ = ch.kill();
                    let _ = ch.wait();
                }
            }
        }
        let text = std::fs::read_to_string(&self.summary_path).map_err(|e| {
            anyhow::anyhow!(
                "{}: {e} (daemon log: {})",
                self.summary_path.display(),
                log_path.display()
            )
        })?;
        Ok(serde_json::from_str(&text)?)
    }
}
