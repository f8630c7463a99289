//! The iceoryx2 set-up every process shares: one configuration per system
//! prefix (so several systems and parallel tests share a machine without
//! seeing each other), quiet logging, and service opening that checks the
//! layout version.
//!
//! Who can reach a set: every iceoryx2 file of a prefix (in `/dev/shm` and
//! `/tmp/iceoryx2`) is readable and writable only by the user running the
//! set, from the moment it exists. [`Ipc::open`] sets the process's umask
//! to 077 first ([`private_umask`]), so what iceoryx2 creates through
//! `open`/`bind` (directories, event sockets) is owner-only. iceoryx2 0.10
//! makes its per-prefix management segment (`…global_mgmt`) 0666 on
//! purpose with `fchmod`, which no umask masks, and a local user watching
//! `/dev/shm` could open it in the moment before the set closed it — and
//! then break every later node of the prefix. So the set never lets
//! iceoryx2 create that segment: [`Ipc::open`] creates it first, owner-only
//! from its creation, as a byte copy of a fresh one iceoryx2 made under a
//! throw-away prefix ([`ensure_private_management_segment`]). It still
//! refuses a prefix any of whose files belongs to another user, and closes
//! any file open to group or others (0600) before and after creating its
//! node.
//!
//! A process that ends with no other process of its prefix alive retires
//! the prefix at exit (see [`retire_prefix`]), so standalone runs leave no
//! files behind.
//!
//! Every service is created with the attribute `dex.layout = LAYOUT_VERSION`.
//! A process that opens a service created by a binary of another layout
//! version is refused with an error naming both versions.

use core::fmt::Debug;
use std::path::PathBuf;

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use shm_layout::LAYOUT_VERSION;
use shm_layout::services::{Event, MAX_NODES, PubSub};

/// The iceoryx2 service variant used everywhere: inter-process, shared
/// memory in `/dev/shm` and `/tmp/iceoryx2`. Every port type of the system
/// is parameterised by it (`Publisher<IpcService, T, ()>`).
pub type IpcService = ipc::Service;

/// Environment variable naming the system prefix; `--prefix` flags override it.
pub const PREFIX_ENV: &str = "DEX_PREFIX";
/// The prefix of a system started without one.
pub const DEFAULT_PREFIX: &str = "dex";
/// Attribute key carrying the layout version of a service's creator.
pub const LAYOUT_ATTRIBUTE: &str = "dex.layout";

/// Failures to set up or open shared memory.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The system prefix has characters iceoryx2 cannot put in a file name.
    #[error(
        "invalid system prefix {0:?}: use 1 to 32 letters, digits, '-' or '_' (set by --prefix or {PREFIX_ENV})"
    )]
    BadPrefix(String),
    /// A service exists that a binary of another layout version created.
    #[error(
        "service {service:?} was created with shared-memory layout version {found}, but this binary uses version {ours}: stop every process of prefix {prefix:?} and start them all from the same build"
    )]
    LayoutMismatch {
        /// The service.
        service: String,
        /// The version recorded by the service's creator.
        found: String,
        /// [`LAYOUT_VERSION`].
        ours: u32,
        /// The system prefix.
        prefix: String,
    },
    /// A file of the prefix belongs to another user, or cannot be closed to others.
    #[error(
        "shared memory of prefix {prefix:?} is not private: {detail}; remove the file (as its owner or root) or use another prefix"
    )]
    NotPrivate {
        /// The system prefix.
        prefix: String,
        /// Which file and what is wrong.
        detail: String,
    },
    /// Anything else iceoryx2 reported.
    #[error("shared memory: {what} {name:?}: {source}")]
    Iceoryx {
        /// What was being done (`open service`, `create publisher`…).
        what: &'static str,
        /// The service or node name.
        name: String,
        /// iceoryx2's typed error, kept as the source.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The prefix cannot be retired while processes still use it.
    #[error("shared memory: retire prefix {prefix:?}: nodes still alive: {}", alive.join(", "))]
    StillInUse {
        /// The system prefix.
        prefix: String,
        /// The nodes still alive.
        alive: Vec<String>,
    },
}

/// iceoryx2's error `e` while doing `what` on `name`, kept as the source.
pub fn ice(
    what: &'static str,
    name: &str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> IpcError {
    IpcError::Iceoryx {
        what,
        name: name.to_string(),
        source: Box::new(e),
    }
}

/// The system prefix from [`PREFIX_ENV`], or [`DEFAULT_PREFIX`].
pub fn prefix_from_env() -> String {
    std::env::var(PREFIX_ENV).unwrap_or_else(|_| DEFAULT_PREFIX.to_string())
}

/// The file-name prefix iceoryx2 uses for a system prefix: every file of the
/// system in `/tmp/iceoryx2` and `/dev/shm` starts with it.
pub fn file_prefix(prefix: &str) -> String {
    format!("dex_{prefix}_")
}

/// Checks a system prefix.
pub fn validate_prefix(prefix: &str) -> Result<(), IpcError> {
    let ok = !prefix.is_empty()
        && prefix.len() <= 32
        && prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(IpcError::BadPrefix(prefix.to_string()))
    }
}

/// The iceoryx2 configuration of a system prefix. Built in code, so no
/// configuration file is looked up and no "No config file" warning is printed.
pub fn config_for(prefix: &str) -> Result<Config, IpcError> {
    validate_prefix(prefix)?;
    let mut config = Config::default();
    config.global.prefix = FileName::new(file_prefix(prefix).as_bytes())
        .map_err(|_| IpcError::BadPrefix(prefix.to_string()))?;
    Ok(config)
}

/// Turns iceoryx2's own logging down to errors (unless `IOX2_LOG_LEVEL` says
/// otherwise), so its informational lines don't reach users.
pub fn quiet_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Every file of a system prefix that iceoryx2 left in `/tmp/iceoryx2` and
/// `/dev/shm` (recursively under the first). Empty after a clean shutdown.
pub fn prefix_files(prefix: &str) -> Vec<PathBuf> {
    let needle = file_prefix(prefix);
    let mut found = Vec::new();
    fn walk(dir: &std::path::Path, needle: &str, found: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() {
                walk(&path, needle, found);
            } else if e.file_name().to_string_lossy().starts_with(needle) {
                found.push(path);
            }
        }
    }
    walk(std::path::Path::new("/tmp/iceoryx2"), &needle, &mut found);
    walk(std::path::Path::new("/dev/shm"), &needle, &mut found);
    found
}

/// Checks that every file of system `prefix` belongs to this user and
/// closes each to group and others (mode `& 0o700`). iceoryx2 creates all
/// but the management segment so already; this is for that one.
pub fn secure_prefix_files(prefix: &str) -> Result<(), IpcError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    for path in prefix_files(prefix) {
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue; // removed meanwhile
        };
        if meta.uid() != me {
            return Err(IpcError::NotPrivate {
                prefix: prefix.to_string(),
                detail: format!(
                    "{} belongs to uid {}, not to this user (uid {me})",
                    path.display(),
                    meta.uid()
                ),
            });
        }
        let mode = meta.mode() & 0o7777;
        if mode & 0o077 != 0 && !meta.file_type().is_symlink() {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & 0o700))
                .map_err(|e| IpcError::NotPrivate {
                    prefix: prefix.to_string(),
                    detail: format!("cannot set {} to mode 0600: {e}", path.display()),
                })?;
        }
    }
    Ok(())
}

/// Sets the process's file-creation mask to 077, so every file and
/// directory it creates from then on is its owner's alone: iceoryx2's
/// files, and also the run directory, recordings, logs and PTY links.
/// Called by [`Ipc::open`], the first thing every process of the set does.
pub fn private_umask() {
    // SAFETY: umask has no preconditions and cannot fail.
    unsafe { libc::umask(0o077) };
}

/// The directory iceoryx2 keeps POSIX shared memory in on Linux.
const SHM_DIR: &str = "/dev/shm";

/// Whether `path` is a management segment (its name ends with `suffix`).
fn is_management_segment(path: &std::path::Path, suffix: &str) -> bool {
    path.file_name()
        .is_some_and(|n| n.to_string_lossy().ends_with(suffix))
}

/// A fresh management segment as iceoryx2 makes it: the part of its file
/// name after the file prefix, and its bytes. Learnt once per process from
/// a node of a throw-away prefix of this process (`x<pid>`), retired at
/// once; that segment is 0666 for a moment too, but nothing ever uses it.
fn management_template(suffix: &str) -> Result<(String, Vec<u8>), IpcError> {
    static TEMPLATE: std::sync::OnceLock<(String, Vec<u8>)> = std::sync::OnceLock::new();
    // Threads of one process share the scratch prefix: one learns it while
    // the others wait (a second node of the prefix, dropped, would remove
    // the segment the first is reading).
    static LEARNING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _learning = LEARNING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(t) = TEMPLATE.get() {
        return Ok(t.clone());
    }
    let scratch = format!("x{}", std::process::id());
    let not_private = |detail: String| IpcError::NotPrivate {
        prefix: scratch.clone(),
        detail,
    };
    let config = config_for(&scratch)?;
    let node_name = NodeName::new("mgmt_template").map_err(|e| ice("name node", &scratch, e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcService>()
        .map_err(|e| ice("create node", &scratch, e))?;
    let found = prefix_files(&scratch)
        .into_iter()
        .find(|p| p.starts_with(SHM_DIR) && is_management_segment(p, suffix));
    let template = found
        .ok_or_else(|| not_private(format!("iceoryx2 made no management segment in {SHM_DIR}")))
        .and_then(|path| {
            let bytes = std::fs::read(&path)
                .map_err(|e| not_private(format!("read {}: {e}", path.display())))?;
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            let rest = name
                .as_deref()
                .and_then(|n| n.strip_prefix(file_prefix(&scratch).as_str()))
                .map(str::to_string)
                .ok_or_else(|| not_private(format!("unexpected name {}", path.display())))?;
            Ok((rest, bytes))
        });
    drop(node);
    let _ = retire_prefix(&scratch);
    let template = template?;
    let _ = TEMPLATE.set(template.clone());
    Ok(template)
}

/// Creates the management segment of `prefix` owner-only (created 0200
/// while it is written, then 0600, as iceoryx2 does for its private
/// segments), unless one is there already (whose owner
/// [`secure_prefix_files`] checks).
pub fn ensure_private_management_segment(prefix: &str, config: &Config) -> Result<(), IpcError> {
    use std::io::Write;
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let suffix = config.global.node.global_mgmt_suffix.to_string();
    let exists = |p: &PathBuf| p.starts_with(SHM_DIR) && is_management_segment(p, &suffix);
    if prefix_files(prefix).iter().any(exists) {
        return Ok(());
    }
    let (rest, bytes) = management_template(&suffix)?;
    let path = std::path::Path::new(SHM_DIR).join(format!("{}{rest}", file_prefix(prefix)));
    let not_private = |detail: String| IpcError::NotPrivate {
        prefix: prefix.to_string(),
        detail,
    };
    let mut file = match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o200)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(&path)
    {
        Ok(f) => f,
        // Another process of the set (or a stranger: refused by the owner check) was first.
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => return Ok(()),
        Err(e) => return Err(not_private(format!("create {}: {e}", path.display()))),
    };
    file.write_all(&bytes)
        .and_then(|()| file.set_permissions(std::fs::Permissions::from_mode(0o600)))
        .map_err(|e| {
            let _ = std::fs::remove_file(&path);
            not_private(format!("write {}: {e}", path.display()))
        })
}

static EXIT_PREFIXES: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

extern "C" fn retire_at_exit() {
    let prefixes = match EXIT_PREFIXES.lock() {
        Ok(p) => p.clone(),
        Err(_) => return,
    };
    for p in prefixes {
        // Refused (and harmless) while any process of the prefix is alive.
        let _ = std::panic::catch_unwind(|| retire_prefix(&p));
    }
}

/// Retires `prefix` when this process exits, if it is the last of its prefix.
fn retire_on_exit(prefix: &str) {
    let Ok(mut list) = EXIT_PREFIXES.lock() else {
        return;
    };
    if list.is_empty() {
        // SAFETY: registers a plain `extern "C"` function without arguments.
        unsafe { libc::atexit(retire_at_exit) };
    }
    if !list.iter().any(|p| p == prefix) {
        list.push(prefix.to_string());
    }
}

/// One process's connection to the shared memory of a system.
#[derive(Debug)]
pub struct Ipc {
    node: Node<IpcService>,
    config: Config,
    prefix: String,
}

impl Ipc {
    /// Creates this process's iceoryx2 node `name` in system `prefix`.
    /// Signals are left to the process (`SignalHandlingMode::Disabled`): each
    /// binary handles SIGINT and SIGTERM itself and shuts down in order.
    pub fn open(name: &str, prefix: &str) -> Result<Self, IpcError> {
        private_umask();
        quiet_logging();
        let config = config_for(prefix)?;
        let node_name = NodeName::new(name).map_err(|e| ice("name node", name, e))?;
        secure_prefix_files(prefix)?;
        ensure_private_management_segment(prefix, &config)?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<IpcService>()
            .map_err(|e| ice("create node", name, e))?;
        secure_prefix_files(prefix)?;
        retire_on_exit(prefix);
        Ok(Self {
            node,
            config,
            prefix: prefix.to_string(),
        })
    }

    /// The system prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<IpcService> {
        &self.node
    }

    /// The iceoryx2 configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    fn verifier() -> Result<AttributeVerifier, IpcError> {
        let key =
            AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).map_err(|e| ice("attribute", "", e))?;
        let value = AttributeValue::new(LAYOUT_VERSION.to_string().as_bytes())
            .map_err(|e| ice("attribute", "", e))?;
        AttributeVerifier::new()
            .require(&key, &value)
            .map_err(|e| ice("attribute", "", e))
    }

    /// The layout version recorded by the creator of service `name`, if the
    /// service exists and differs from ours.
    fn foreign_layout(&self, name: &ServiceName, pattern: MessagingPattern) -> Option<String> {
        let details = IpcService::details(name, &self.config, pattern)
            .ok()
            .flatten()?;
        let key = AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).ok()?;
        let found = details
            .static_details
            .attributes()
            .key_value(&key, 0)
            .map(|v| v.to_string())
            .unwrap_or_else(|| "none".to_string());
        (found != LAYOUT_VERSION.to_string()).then_some(found)
    }

    fn mismatch(&self, name: &ServiceName, found: String) -> IpcError {
        IpcError::LayoutMismatch {
            service: name.to_string(),
            found,
            ours: LAYOUT_VERSION,
            prefix: self.prefix.clone(),
        }
    }

    /// Refuses service `name` if a binary of another layout version created it.
    fn refuse_foreign(
        &self,
        name: &ServiceName,
        pattern: MessagingPattern,
    ) -> Result<(), IpcError> {
        match self.foreign_layout(name, pattern) {
            Some(found) => Err(self.mismatch(name, found)),
            None => Ok(()),
        }
    }

    /// An open failure, or the layout mismatch that explains it.
    fn mismatch_or(&self, name: &ServiceName, pattern: MessagingPattern, e: IpcError) -> IpcError {
        match self.foreign_layout(name, pattern) {
            Some(found) => self.mismatch(name, found),
            None => e,
        }
    }

    /// Opens (or creates) publish-subscribe service `spec` with payload `T`,
    /// refusing one created by another layout version.
    pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
        &self,
        spec: &PubSub,
    ) -> Result<PortFactory<IpcService, T, ()>, IpcError> {
        let name = ServiceName::new(spec.name).map_err(|e| ice("name service", spec.name, e))?;
        self.refuse_foreign(&name, MessagingPattern::PublishSubscribe)?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(spec.history)
            .subscriber_max_buffer_size(spec.buffer.max(spec.history).max(1))
            .max_publishers(spec.max_publishers)
            .max_subscribers(spec.max_subscribers)
            .max_nodes(MAX_NODES)
            .enable_safe_overflow(true)
            .open_or_create_with_attributes(&Self::verifier()?)
            .map_err(|e| {
                self.mismatch_or(
                    &name,
                    MessagingPattern::PublishSubscribe,
                    ice("open service", spec.name, e),
                )
            })
    }

    /// A publisher on service `spec`.
    pub fn publisher<T: Debug + ZeroCopySend + 'static>(
        &self,
        spec: &PubSub,
    ) -> Result<Publisher<IpcService, T, ()>, IpcError> {
        self.pubsub::<T>(spec)?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| ice("create publisher", spec.name, e))
    }

    /// A subscriber on service `spec` (with the service's history).
    pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
        &self,
        spec: &PubSub,
    ) -> Result<Subscriber<IpcService, T, ()>, IpcError> {
        self.pubsub::<T>(spec)?
            .subscriber_builder()
            .create()
            .map_err(|e| ice("create subscriber", spec.name, e))
    }

    fn event_service(
        &self,
        spec: &Event,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<IpcService>, IpcError> {
        let name = ServiceName::new(spec.name).map_err(|e| ice("name service", spec.name, e))?;
        self.refuse_foreign(&name, MessagingPattern::Event)?;
        self.node
            .service_builder(&name)
            .event()
            .event_id_max_value(spec.event_id_max)
            .max_nodes(MAX_NODES)
            .open_or_create_with_attributes(&Self::verifier()?)
            .map_err(|e| {
                self.mismatch_or(
                    &name,
                    MessagingPattern::Event,
                    ice("open service", spec.name, e),
                )
            })
    }

    /// A notifier on event service `spec`.
    pub fn notifier(&self, spec: &Event) -> Result<Notifier<IpcService>, IpcError> {
        self.event_service(spec)?
            .notifier_builder()
            .create()
            .map_err(|e| ice("create notifier", spec.name, e))
    }

    /// A listener on event service `spec`.
    pub fn listener(&self, spec: &Event) -> Result<Listener<IpcService>, IpcError> {
        self.event_service(spec)?
            .listener_builder()
            .create()
            .map_err(|e| ice("create listener", spec.name, e))
    }

    /// Removes the shared-memory resources of every dead node of this system
    /// (a process that was killed cannot clean up after itself). Returns how
    /// many dead nodes were cleaned.
    pub fn cleanup_dead_nodes(&self) -> usize {
        let mut cleaned = 0;
        let _ = Node::<IpcService>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state
                && view.try_remove_stale_resources().is_ok()
            {
                cleaned += 1;
            }
            CallbackProgression::Continue
        });
        cleaned
    }

    /// Names of the living nodes of this system.
    pub fn alive_nodes(&self) -> Vec<String> {
        let mut names = Vec::new();
        let _ = Node::<IpcService>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state
                && let Some(details) = view.details()
            {
                names.push(details.name().to_string());
            }
            CallbackProgression::Continue
        });
        names
    }
}

/// Retires system `prefix` once none of its processes is alive: removes the
/// resources of its dead nodes and iceoryx2's per-prefix management segment
/// (which iceoryx2 keeps on purpose between runs), so that nothing of the
/// prefix is left in `/tmp/iceoryx2` or `/dev/shm`. Returns the files still
/// there afterwards (empty on success). Refuses while a node lives.
pub fn retire_prefix(prefix: &str) -> Result<Vec<PathBuf>, IpcError> {
    let config = config_for(prefix)?;
    let mut alive = Vec::new();
    let _ = Node::<IpcService>::list(&config, |state| {
        match state {
            NodeState::Alive(view) => alive.push(
                view.details()
                    .as_ref()
                    .map(|d| d.name().to_string())
                    .unwrap_or_else(|| "?".to_string()),
            ),
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            _ => {}
        }
        CallbackProgression::Continue
    });
    if !alive.is_empty() {
        return Err(IpcError::StillInUse {
            prefix: prefix.to_string(),
            alive,
        });
    }
    remove_management_segment(prefix, &config);
    Ok(prefix_files(prefix))
}

/// Removes iceoryx2's per-prefix management segment (a node counter that
/// iceoryx2 keeps between runs on purpose). Call only when no node of the
/// prefix is alive: a process starting at that moment recreates it.
///
/// iceoryx2 0.10 has no production API for this: its segment type is
/// crate-private and the one public remover lives in `iceoryx2::testing`,
/// which is not meant for production code. The segment is a file of the
/// prefix like every other (in `/dev/shm`, named with the prefix's file
/// prefix and the configuration's `global_mgmt_suffix`), found by the same
/// scan that [`secure_prefix_files`] uses, and removing that file is what
/// iceoryx2's own remover does for this storage.
fn remove_management_segment(prefix: &str, config: &Config) {
    let suffix = config.global.node.global_mgmt_suffix.to_string();
    for path in prefix_files(prefix) {
        if is_management_segment(&path, &suffix) {
            // Gone already (another process retired the prefix) is fine.
            let _ = std::fs::remove_file(&path);
        }
    }
}

/// Number of dead nodes of system `prefix` whose resources are still there
/// (looked up without creating a node, which would clean them itself).
pub fn dead_nodes(prefix: &str) -> Result<usize, IpcError> {
    let config = config_for(prefix)?;
    let mut n = 0;
    let _ = Node::<IpcService>::list(&config, |state| {
        if let NodeState::Dead(_) = state {
            n += 1;
        }
        CallbackProgression::Continue
    });
    Ok(n)
}
