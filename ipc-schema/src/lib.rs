//! dexrig-ipc-schema: the contract between dexrig processes over iceoryx2 shared memory: the
//! types and names of [`dexrig_contract`] (re-exported here), and the iceoryx2 glue that opens
//! every service with them.
//!
//! | item | what |
//! |---|---|
//! | everything of [`dexrig_contract`] | frame header, messages, names, limits, recording topics, clock, percentile |
//! | [`open_depth_service`] / [`open_depth_event`] / [`open_truth_service`] / [`open_pose_service`] | open-or-create with [`LIMITS`] |
//! | [`create_node`] | every process's iceoryx2 node, with the config of [`iceoryx2_config`] (`$DEXRIG_ICEORYX2_CONFIG`, else `/etc/dexrig/iceoryx2.toml`, else built in) |
//! | [`IpcError`] / [`iox`] | iceoryx2's errors, naming what was being done |
//!
//! Whoever creates a service first fixes its limits, and iceoryx2's default allows only two
//! publishers, so every process goes through the helpers here.

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::prelude::*;

pub use dexrig_contract::*;

/// The truth publish-subscribe service type.
pub type TruthService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, TruthMessage, ()>;

/// Opens (or creates, with [`LIMITS`]) the truth service `name`.
///
/// # Errors
/// An invalid name, or an existing service with other limits or types.
pub fn open_truth_service(node: &Node<ipc::Service>, name: &str) -> Result<TruthService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    with_limits(
        node.service_builder(&sn)
            .publish_subscribe::<TruthMessage>(),
    )
    .open_or_create()
    .map_err(iox(format!("open truth service '{name}'")))
}

/// The pose publish-subscribe service type.
pub type PoseService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, PoseMessage, ()>;

/// Opens (or creates, with [`LIMITS`]) the pose service `name`.
///
/// # Errors
/// An invalid name, or an existing service with other limits or types.
pub fn open_pose_service(node: &Node<ipc::Service>, name: &str) -> Result<PoseService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    with_limits(node.service_builder(&sn).publish_subscribe::<PoseMessage>())
        .open_or_create()
        .map_err(iox(format!("open pose service '{name}'")))
}

/// The depth publish-subscribe service type.
pub type DepthService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [u16],
    FrameHeader,
>;
/// The wake-up event service type.
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Errors of iceoryx2 calls: what was being done (naming the service, port or camera), with
/// iceoryx2's own error kept as the typed source.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// An iceoryx2 failure.
    #[error("{what}: {source}")]
    Iceoryx {
        /// What failed (names the service).
        what: String,
        /// iceoryx2's error (e.g. `PublisherCreateError`, `NodeCreationFailure`).
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The iceoryx2 config file could not be read or is not a valid iceoryx2 config.
    #[error("iceoryx2 config {path} ({origin}): {message}")]
    Config {
        /// The config file.
        path: String,
        /// How the file was chosen (`$DEXRIG_ICEORYX2_CONFIG` or the installed default).
        origin: String,
        /// What is wrong (names the key for an unknown key).
        message: String,
    },
    /// iceoryx2 could not create this process's node.
    #[error("{what}: {source} ({context})")]
    Node {
        /// What the node was for.
        what: String,
        /// iceoryx2's error.
        source: NodeCreationFailure,
        /// The config's origin ([`ConfigOrigin`]) and `global.root-path`, then, when the
        /// root folder (or `/dev/shm`) is unusable to this process, what is wrong and how to
        /// fix it.
        context: String,
    },
}

impl IpcError {
    /// Wraps iceoryx2's error `source` with what was being done.
    pub fn iceoryx<E: std::error::Error + Send + Sync + 'static>(
        what: impl Into<String>,
        source: E,
    ) -> Self {
        Self::Iceoryx {
            what: what.into(),
            source: Box::new(source),
        }
    }
}

/// `map_err` adapter: [`IpcError::iceoryx`] with `what`.
pub fn iox<E: std::error::Error + Send + Sync + 'static>(
    what: impl Into<String>,
) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError::iceoryx(what, e)
}

/// Environment variable naming the iceoryx2 config file every dexrig process loads.
pub const ICEORYX2_CONFIG_ENV: &str = "DEXRIG_ICEORYX2_CONFIG";
/// The installed iceoryx2 config (`systemd/install.sh`), read when [`ICEORYX2_CONFIG_ENV`] is
/// unset and the file exists.
pub const ICEORYX2_CONFIG_PATH: &str = "/etc/dexrig/iceoryx2.toml";

/// Where a process's iceoryx2 config came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigOrigin {
    /// The file named by [`ICEORYX2_CONFIG_ENV`].
    Env(std::path::PathBuf),
    /// [`ICEORYX2_CONFIG_PATH`] (or the path given to [`iceoryx2_config_from`]).
    Installed(std::path::PathBuf),
    /// No file: [`builtin_iceoryx2_config`].
    BuiltIn,
}

impl std::fmt::Display for ConfigOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Env(p) => write!(f, "{} (from ${ICEORYX2_CONFIG_ENV})", p.display()),
            Self::Installed(p) => write!(f, "{}", p.display()),
            Self::BuiltIn => write!(
                f,
                "built in (${ICEORYX2_CONFIG_ENV} unset, no {ICEORYX2_CONFIG_PATH})"
            ),
        }
    }
}

/// dexrig's iceoryx2 config when no file is given: iceoryx2's own defaults (root
/// `/tmp/iceoryx2/`, prefix `iox2_`, dead nodes cleaned up when a node is created), so
/// processes with and without `systemd/iceoryx2.toml` (which repeats them) and iceoryx2's own
/// tools (`iox2`) share one instance. Service limits do not come from here: every service is
/// created with [`LIMITS`].
pub fn builtin_iceoryx2_config() -> Config {
    Config::default()
}

/// Keys an iceoryx2 0.10 config may hold that are absent from a serialised default config
/// (options that default to none); anything under them is accepted.
const OPTIONAL_CONFIG_KEYS: &[&str] = &[
    "global.service.flatbuffer-schema-path",
    "defaults.event.deadline",
    "defaults.event.notifier-created-event",
    "defaults.event.notifier-dropped-event",
    "defaults.event.notifier-dead-event",
];

/// The first key of `file` (dotted path) that `known` (the default config as TOML) lacks.
fn unknown_key(file: &toml::Table, known: &toml::Table, prefix: &str) -> Option<String> {
    for (k, v) in file {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if OPTIONAL_CONFIG_KEYS.contains(&path.as_str()) {
            continue;
        }
        match (v, known.get(k)) {
            (_, None) => return Some(path),
            (toml::Value::Table(t), Some(toml::Value::Table(kt))) => {
                if let Some(u) = unknown_key(t, kt, &path) {
                    return Some(u);
                }
            }
            _ => {}
        }
    }
    None
}

/// Parses an iceoryx2 config file's text. Every key must be one iceoryx2 0.10 knows (a typo
/// is an error naming the key, not a silently ignored setting); absent keys keep iceoryx2's
/// defaults.
///
/// # Errors
/// A TOML syntax error, a wrong type, or an unknown key (as text).
pub fn parse_iceoryx2_config(text: &str) -> Result<Config, String> {
    let table: toml::Table = toml::from_str(text).map_err(|e| e.to_string().trim().to_owned())?;
    let known: toml::Table = toml::Table::try_from(Config::default()).map_err(|e| e.to_string())?;
    if let Some(k) = unknown_key(&table, &known, "") {
        return Err(format!("unknown key '{k}' (not an iceoryx2 0.10 setting)"));
    }
    toml::from_str(text).map_err(|e| e.to_string().trim().to_owned())
}

/// [`iceoryx2_config`] with the variable's value and the installed path given (for tests).
///
/// # Errors
/// As [`iceoryx2_config`].
pub fn iceoryx2_config_from(
    env: Option<std::ffi::OsString>,
    installed: &std::path::Path,
) -> Result<(Config, ConfigOrigin), IpcError> {
    let origin = match env.filter(|v| !v.is_empty()) {
        Some(v) => ConfigOrigin::Env(v.into()),
        None => match std::fs::symlink_metadata(installed) {
            Ok(_) => ConfigOrigin::Installed(installed.to_owned()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok((builtin_iceoryx2_config(), ConfigOrigin::BuiltIn))
            }
            Err(e) => {
                return Err(IpcError::Config {
                    path: installed.display().to_string(),
                    origin: "installed default".into(),
                    message: e.to_string(),
                })
            }
        },
    };
    let (path, how) = match &origin {
        ConfigOrigin::Env(p) => (p.clone(), format!("${ICEORYX2_CONFIG_ENV}")),
        ConfigOrigin::Installed(p) => (p.clone(), "installed default".to_owned()),
        ConfigOrigin::BuiltIn => return Ok((builtin_iceoryx2_config(), origin)),
    };
    let err = |message: String| IpcError::Config {
        path: path.display().to_string(),
        origin: how.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| err(e.to_string()))?;
    let cfg = parse_iceoryx2_config(&text).map_err(err)?;
    Ok((cfg, origin))
}

/// The iceoryx2 config of this process: the file named by `$DEXRIG_ICEORYX2_CONFIG` if set,
/// else `/etc/dexrig/iceoryx2.toml` if it exists, else [`builtin_iceoryx2_config`]. Nothing is
/// printed (iceoryx2's "No config file was loaded" warning comes only from its global config,
/// which [`create_node`] does not fall back on).
///
/// # Errors
/// The chosen file cannot be read or is not a valid config (the error names the file, and the
/// key when one is unknown).
pub fn iceoryx2_config() -> Result<(Config, ConfigOrigin), IpcError> {
    iceoryx2_config_from(
        std::env::var_os(ICEORYX2_CONFIG_ENV),
        std::path::Path::new(ICEORYX2_CONFIG_PATH),
    )
}

/// Creates this process's iceoryx2 node with [`iceoryx2_config`] and `signal_handling`
/// (dexrig's processes use [`SignalHandlingMode::Disabled`] and handle SIGTERM themselves).
/// Every dexrig process creates its nodes here, so all of them join the same iceoryx2
/// instance (root folder and prefix). `what` says what the node is for, in errors.
///
/// # Errors
/// The config cannot be loaded, or iceoryx2 fails to create the node: then the error names
/// the config, its root folder and, when the root folder (or `/dev/shm`) is unusable to this
/// process (another user's `/tmp/iceoryx2`, say), who owns it and how to fix it.
pub fn create_node(
    what: &str,
    signal_handling: SignalHandlingMode,
) -> Result<Node<ipc::Service>, IpcError> {
    let (cfg, origin) = iceoryx2_config()?;
    // Also iceoryx2's global config (what it falls back on when it cleans up after a dead
    // node whose own config is unreadable), so that it never loads defaults behind our back.
    match &origin {
        ConfigOrigin::Env(p) | ConfigOrigin::Installed(p) => set_global_config_from(p),
        // iceoryx2 0.10 takes a global config only from a file: write the built-in one to a
        // file of this process's own, load it, and remove it again.
        ConfigOrigin::BuiltIn => {
            if let Ok(text) = toml::to_string(&cfg) {
                let p = std::env::temp_dir().join(format!(
                    "dexrig-iceoryx2-builtin-{}.toml",
                    std::process::id()
                ));
                if std::fs::write(&p, text).is_ok() {
                    set_global_config_from(&p);
                }
                let _ = std::fs::remove_file(&p);
            }
        }
    }
    create_node_with(&cfg, &origin, what, signal_handling)
}

/// Sets iceoryx2's global config from `path` once per process (later calls, and a file that
/// cannot be read, leave it as it is: the node itself is always created with the config given).
fn set_global_config_from(path: &std::path::Path) {
    if let Ok(fp) = FilePath::new(path.as_os_str().as_encoded_bytes()) {
        let _ = Config::setup_global_config_from_file(&fp);
    }
}

/// [`create_node`] with the config given.
fn create_node_with(
    cfg: &Config,
    origin: &ConfigOrigin,
    what: &str,
    signal_handling: SignalHandlingMode,
) -> Result<Node<ipc::Service>, IpcError> {
    NodeBuilder::new()
        .config(cfg)
        .signal_handling_mode(signal_handling)
        .create::<ipc::Service>()
        .map_err(|source| {
            let root = cfg.global.root_path().to_string();
            let hint = root_folder_hint(std::path::Path::new(&root), origin)
                .map(|h| format!("; {h}"))
                .unwrap_or_default();
            IpcError::Node {
                what: what.to_owned(),
                source,
                context: format!("iceoryx2 config: {origin}; root {root}{hint}"),
            }
        })
}

/// Why this process cannot use iceoryx2's `root` folder (or `/dev/shm`), and the fix; `None`
/// when nothing visible is wrong.
pub fn root_folder_hint(root: &std::path::Path, origin: &ConfigOrigin) -> Option<String> {
    use rustix::fs::Access;
    use std::os::unix::fs::MetadataExt;
    let uid = rustix::process::geteuid().as_raw();
    let where_set = match origin {
        ConfigOrigin::Env(p) | ConfigOrigin::Installed(p) => p.display().to_string(),
        ConfigOrigin::BuiltIn => format!("{ICEORYX2_CONFIG_PATH} (or ${ICEORYX2_CONFIG_ENV})"),
    };
    let rw = Access::WRITE_OK | Access::EXEC_OK;
    // The root itself, then the folders iceoryx2 keeps in it.
    for dir in [root.to_owned(), root.join("nodes"), root.join("services")] {
        let Ok(md) = std::fs::metadata(&dir) else {
            continue;
        };
        if !md.is_dir() {
            return Some(format!(
                "{} is not a folder: remove it, or set global.root-path in {where_set}",
                dir.display()
            ));
        }
        if rustix::fs::access(&dir, rw).is_err() {
            return Some(format!(
                "{} belongs to uid {} (mode {:04o}) and this process (uid {uid}) cannot create \
                 files in it: another user's iceoryx2 instance holds it; stop that user's \
                 iceoryx2 processes and remove it (`rm -rf {}` as its owner or root), or set \
                 global.root-path in {where_set} to a folder of this user",
                dir.display(),
                md.uid(),
                md.mode() & 0o7777,
                root.display()
            ));
        }
    }
    if std::fs::metadata(root).is_err() {
        // Not there: iceoryx2 creates it, which needs a writable parent.
        if let Some(parent) = root.parent().filter(|p| !p.as_os_str().is_empty()) {
            if rustix::fs::access(parent, rw).is_err() {
                return Some(format!(
                    "{} does not exist and this process (uid {uid}) cannot create it in {} \
                     (read-only, e.g. under systemd's ProtectSystem=strict: create it first, \
                     /etc/tmpfiles.d/dexrig.conf, and list it in ReadWritePaths=)",
                    root.display(),
                    parent.display()
                ));
            }
        }
    }
    let shm = std::path::Path::new("/dev/shm");
    if shm.is_dir() && rustix::fs::access(shm, rw).is_err() {
        return Some(format!(
            "/dev/shm is not writable by this process (uid {uid}): iceoryx2 keeps its segments there"
        ));
    }
    None
}

/// Applies [`LIMITS`] to a publish-subscribe service builder (no history: late joiners get
/// only new frames).
fn with_limits<P, H>(
    b: iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service>,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, H, ipc::Service>
where
    P: std::fmt::Debug + IceoryxSend + ?Sized,
    H: std::fmt::Debug + ZeroCopySend,
{
    b.max_publishers(LIMITS.max_publishers)
        .max_subscribers(LIMITS.max_subscribers)
        .subscriber_max_buffer_size(LIMITS.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(LIMITS.subscriber_max_borrowed_samples)
        .max_nodes(LIMITS.max_nodes)
        .history_size(0)
}

/// Opens (or creates, with [`LIMITS`]) the depth service `name`.
///
/// # Errors
/// An invalid name, or an existing service with other limits or types.
pub fn open_depth_service(node: &Node<ipc::Service>, name: &str) -> Result<DepthService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    with_limits(
        node.service_builder(&sn)
            .publish_subscribe::<[u16]>()
            .user_header::<FrameHeader>(),
    )
    .open_or_create()
    .map_err(iox(format!("open depth service '{name}'")))
}

/// Opens (or creates, with [`LIMITS`]) the event service of the same name.
///
/// # Errors
/// An invalid name, or an existing service with other limits.
pub fn open_depth_event(node: &Node<ipc::Service>, name: &str) -> Result<EventService, IpcError> {
    let sn: ServiceName = name
        .try_into()
        .map_err(iox(format!("service name '{name}'")))?;
    node.service_builder(&sn)
        .event()
        .max_notifiers(LIMITS.max_publishers)
        .max_listeners(LIMITS.max_subscribers)
        .max_nodes(LIMITS.max_nodes)
        .open_or_create()
        .map_err(iox(format!("open event service '{name}'")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch folder removed on drop.
    struct Scratch(std::path::PathBuf);

    impl Scratch {
        fn new(tag: &str) -> Self {
            let d = std::env::temp_dir().join(format!(
                "dexrig-ipc-{tag}-{}-{:?}",
                std::process::id(),
                std::thread::current().id()
            ));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn the_shipped_config_is_the_built_in_one() {
        let shipped = parse_iceoryx2_config(include_str!("../../systemd/iceoryx2.toml")).unwrap();
        assert_eq!(shipped, builtin_iceoryx2_config());
        assert_eq!(shipped.global.root_path().to_string(), "/tmp/iceoryx2/");
    }

    #[test]
    fn config_files_are_checked_key_by_key() {
        let c = parse_iceoryx2_config("[global]\nroot-path = \"/run/x/\"\n").unwrap();
        assert_eq!(c.global.root_path().to_string(), "/run/x/");
        assert_eq!(c.global.prefix, builtin_iceoryx2_config().global.prefix);
        let c = parse_iceoryx2_config("[defaults.event]\ndeadline = { secs = 1, nanos = 0 }\n")
            .unwrap();
        assert_eq!(
            c.defaults.event.deadline,
            Some(std::time::Duration::from_secs(1))
        );
        let e = parse_iceoryx2_config("[global.node]\ncleanup-dead-nodes = true\n").unwrap_err();
        assert!(e.contains("'global.node.cleanup-dead-nodes'"), "{e}");
        let e = parse_iceoryx2_config("[global]\nroot_path = \"/x/\"\n").unwrap_err();
        assert!(e.contains("'global.root_path'"), "{e}");
        let e = parse_iceoryx2_config("[global]\nprefix = 3\n").unwrap_err();
        assert!(e.contains("prefix") || e.contains("line 2"), "{e}");
        assert!(parse_iceoryx2_config("[global\n").is_err());
    }

    #[test]
    fn the_config_comes_from_the_variable_then_the_installed_file_then_built_in() {
        let d = Scratch::new("cfg");
        let installed = d.0.join("iceoryx2.toml");
        let (c, o) = iceoryx2_config_from(None, &installed).unwrap();
        assert_eq!((c, o), (builtin_iceoryx2_config(), ConfigOrigin::BuiltIn));
        std::fs::write(&installed, "[global]\nprefix = \"inst_\"\n").unwrap();
        let (c, o) = iceoryx2_config_from(Some("".into()), &installed).unwrap();
        assert_eq!(o, ConfigOrigin::Installed(installed.clone()));
        assert_eq!(c.global.prefix.to_string(), "inst_");
        let env = d.0.join("env.toml");
        std::fs::write(&env, "[global]\nprefix = \"env_\"\n").unwrap();
        let (c, o) = iceoryx2_config_from(Some(env.clone().into()), &installed).unwrap();
        assert_eq!(o, ConfigOrigin::Env(env.clone()));
        assert_eq!(c.global.prefix.to_string(), "env_");
        assert!(o.to_string().contains(ICEORYX2_CONFIG_ENV), "{o}");
        // A variable naming a missing file is an error, not a silent fallback.
        let missing = d.0.join("missing.toml");
        let e = iceoryx2_config_from(Some(missing.clone().into()), &installed)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&missing.display().to_string()) && e.contains(ICEORYX2_CONFIG_ENV),
            "{e}"
        );
        std::fs::write(&installed, "[global]\nrootpath = \"/x/\"\n").unwrap();
        let e = iceoryx2_config_from(None, &installed)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&installed.display().to_string()) && e.contains("global.rootpath"),
            "{e}"
        );
    }

    #[test]
    fn a_root_folder_that_is_a_file_is_named() {
        let d = Scratch::new("rootfile");
        let root = d.0.join("iceoryx2");
        std::fs::write(&root, "").unwrap();
        let h = root_folder_hint(&root, &ConfigOrigin::BuiltIn).unwrap();
        assert!(
            h.contains(&root.display().to_string()) && h.contains("not a folder"),
            "{h}"
        );
        std::fs::remove_file(&root).unwrap();
        std::fs::create_dir(&root).unwrap();
        assert_eq!(root_folder_hint(&root, &ConfigOrigin::BuiltIn), None);
    }

    /// Another user's root folder (mode 0700): node creation fails, and the error names the
    /// folder, its owner and the fix. Needs root (the test thread switches to uid 65534);
    /// skipped with a message otherwise.
    #[test]
    fn another_users_root_folder_is_named_in_the_node_error() {
        if rustix::process::geteuid().as_raw() != 0 {
            eprintln!("skipped: needs root to act as another uid");
            return;
        }
        let d = Scratch::new("otheruid");
        let root = d.0.join("iox2-root");
        std::fs::create_dir(&root).unwrap();
        std::fs::create_dir(root.join("nodes")).unwrap();
        std::fs::set_permissions(&root, std::os::unix::fs::PermissionsExt::from_mode(0o700))
            .unwrap();
        std::fs::set_permissions(&d.0, std::os::unix::fs::PermissionsExt::from_mode(0o755))
            .unwrap();
        let cfg_file = d.0.join("iceoryx2.toml");
        std::fs::write(
            &cfg_file,
            format!(
                "[global]\nroot-path = \"{}/\"\nprefix = \"dxt{}_\"\n",
                root.display(),
                std::process::id()
            ),
        )
        .unwrap();
        std::fs::set_permissions(
            &cfg_file,
            std::os::unix::fs::PermissionsExt::from_mode(0o644),
        )
        .unwrap();
        let (cfg, origin) =
            iceoryx2_config_from(Some(cfg_file.clone().into()), std::path::Path::new("/none"))
                .unwrap();
        let root2 = root.clone();
        // A thread of its own with uid 65534 (rustix changes only the calling thread).
        let e = std::thread::spawn(move || {
            let nobody = rustix::process::Uid::from_raw(65534);
            rustix::thread::set_thread_res_uid(nobody, nobody, nobody)?;
            let hint = root_folder_hint(&root2, &origin);
            let e = create_node_with(&cfg, &origin, "test node", SignalHandlingMode::Disabled)
                .err()
                .map(|e| e.to_string());
            Ok::<_, rustix::io::Errno>((hint, e))
        })
        .join()
        .unwrap();
        let (hint, err) = match e {
            Ok(v) => v,
            Err(e) => {
                eprintln!("skipped: cannot act as uid 65534 here (setresuid: {e})");
                return;
            }
        };
        let hint = hint.unwrap();
        assert!(
            hint.contains(&root.display().to_string())
                && hint.contains("uid 0")
                && hint.contains("mode 0700")
                && hint.contains("uid 65534")
                && hint.contains(&cfg_file.display().to_string()),
            "{hint}"
        );
        let err = err.expect("node creation in another user's folder must fail");
        assert!(
            err.contains("test node")
                && err.contains("mode 0700")
                && err.contains("uid 65534")
                && err.contains("global.root-path"),
            "{err}"
        );
        // What iceoryx2 left in /dev/shm before it failed (this test's own prefix).
        let prefix = format!("dxt{}_", std::process::id());
        for f in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            if f.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(f.path());
            }
        }
    }
}
