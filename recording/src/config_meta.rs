//! The `dexrig.config` metadata record, typed: the configuration a recording was made with,
//! its flags, each mesh by path and hash, and each camera's depth unit. The daemon (and
//! `dexrig import-dexycb`) write it at the head of every file; `dexrig fit`, `eval`, `export`,
//! `replay` and `render` read it back through [`ConfigMetadata::from_record`].

use std::collections::BTreeMap;
use std::path::PathBuf;

use dexrig_contract::recording as rec;

/// The `dexrig.config` record's content. Every key is optional on reading (older recordings
/// and other writers leave some out); unknown keys are ignored.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConfigMetadata {
    /// The configuration's TOML text.
    pub toml: Option<String>,
    /// The folder its relative paths are resolved against.
    pub base_dir: Option<String>,
    /// Where the configuration was read from.
    pub path: Option<String>,
    /// The daemon's flags, space-separated (`--init-from-truth`, `--record-truth`).
    pub flags: Option<String>,
    /// Per object name: `"<mesh path or builtin> <content hash>"`.
    pub meshes: BTreeMap<String, String>,
    /// Per camera serial: its depth unit as written (m per count).
    pub depth_units: BTreeMap<String, String>,
}

impl ConfigMetadata {
    /// The record's content, `None` when `m` is another record.
    #[must_use]
    pub fn from_record(m: &mcap::records::Metadata) -> Option<Self> {
        if m.name != rec::CONFIG_METADATA {
            return None;
        }
        let mut out = Self::default();
        for (k, v) in &m.metadata {
            let v = v.clone();
            if let Some(name) = k.strip_prefix(rec::CONFIG_KEY_MESH) {
                out.meshes.insert(name.to_owned(), v);
            } else if let Some(serial) = k.strip_prefix(rec::CONFIG_KEY_DEPTH_UNIT) {
                out.depth_units.insert(serial.to_owned(), v);
            } else {
                match k.as_str() {
                    rec::CONFIG_KEY_TOML => out.toml = Some(v),
                    rec::CONFIG_KEY_BASE => out.base_dir = Some(v),
                    rec::CONFIG_KEY_PATH => out.path = Some(v),
                    rec::CONFIG_KEY_FLAGS => out.flags = Some(v),
                    _ => {}
                }
            }
        }
        Some(out)
    }

    /// The metadata record of this content (name [`rec::CONFIG_METADATA`]).
    #[must_use]
    pub fn to_record(&self) -> mcap::records::Metadata {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: &Option<String>| {
            if let Some(v) = v {
                m.insert(k.to_owned(), v.clone());
            }
        };
        put(rec::CONFIG_KEY_TOML, &self.toml);
        put(rec::CONFIG_KEY_BASE, &self.base_dir);
        put(rec::CONFIG_KEY_PATH, &self.path);
        put(rec::CONFIG_KEY_FLAGS, &self.flags);
        for (name, v) in &self.meshes {
            m.insert(format!("{}{name}", rec::CONFIG_KEY_MESH), v.clone());
        }
        for (serial, v) in &self.depth_units {
            m.insert(format!("{}{serial}", rec::CONFIG_KEY_DEPTH_UNIT), v.clone());
        }
        mcap::records::Metadata {
            name: rec::CONFIG_METADATA.to_owned(),
            metadata: m,
        }
    }

    /// The folder relative paths resolve against (`.` when not recorded).
    #[must_use]
    pub fn base(&self) -> PathBuf {
        self.base_dir
            .as_deref()
            .map_or_else(|| PathBuf::from("."), PathBuf::from)
    }

    /// The name the configuration's errors give it, for a recording at `recording`.
    #[must_use]
    pub fn config_name(&self, recording: &str) -> String {
        self.path.as_ref().map_or_else(
            || format!("{recording} (recorded configuration)"),
            |p| format!("{p} (recorded in {recording})"),
        )
    }

    /// Camera `serial`'s recorded depth unit (m per count), when recorded, finite and positive.
    #[must_use]
    pub fn depth_unit_m(&self, serial: &str) -> Option<f32> {
        self.depth_units
            .get(serial)
            .and_then(|v| v.parse::<f32>().ok())
            .filter(|u| u.is_finite() && *u > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_as_written_and_other_records_are_not_it() {
        let mut m = ConfigMetadata {
            toml: Some("[cameras]\nsim = 2\n".into()),
            base_dir: Some("/etc/dexrig".into()),
            path: None,
            flags: Some("--record-truth".into()),
            ..ConfigMetadata::default()
        };
        m.meshes.insert("can".into(), "builtin sha256:00".into());
        m.depth_units.insert("sim00".into(), "0.001".into());
        m.depth_units.insert("bad".into(), "-1".into());
        let r = m.to_record();
        assert_eq!(
            r.metadata.get("mesh/can").map(String::as_str),
            Some("builtin sha256:00")
        );
        assert_eq!(ConfigMetadata::from_record(&r), Some(m.clone()));
        assert_eq!(m.depth_unit_m("sim00"), Some(0.001));
        assert_eq!(m.depth_unit_m("bad"), None);
        assert_eq!(m.depth_unit_m("none"), None);
        assert_eq!(m.config_name("a.mcap"), "a.mcap (recorded configuration)");
        let other = mcap::records::Metadata {
            name: "other".into(),
            metadata: BTreeMap::new(),
        };
        assert_eq!(ConfigMetadata::from_record(&other), None);
    }
}
