//! Driver counters (packets, frames, dropped, malformed) and one-warning-per-kind logging.

use std::collections::BTreeMap;

/// Counters every driver keeps and logs.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    /// Packets (or files) read.
    pub packets: u64,
    /// Frames published (or dumped).
    pub frames: u64,
    /// Frames not published: partial rotations, frames the transport could not send.
    pub dropped: u64,
    /// Packets or files rejected as bad input, all kinds together.
    pub malformed: u64,
    /// Packets recognised and skipped on purpose (GPS position, IMU).
    pub skipped: u64,
    /// Rejections by kind (`truncated`, `unknown_product`, ...).
    pub by_kind: BTreeMap<&'static str, u64>,
    /// The last warning logged (empty: none), also in the driver status.
    pub last_warning: String,
}

impl Counters {
    /// Counts one rejected input of `kind`; returns true the first time this kind is
    /// seen, so the caller logs one warning per kind.
    pub fn malformed(&mut self, kind: &'static str) -> bool {
        self.malformed += 1;
        let n = self.by_kind.entry(kind).or_insert(0);
        *n += 1;
        *n == 1
    }

    /// Logs `text` on stderr and keeps it as the last warning.
    pub fn warn(&mut self, text: String) {
        eprintln!("{text}");
        self.last_warning = text;
    }

    /// One log line: `packets=… frames=… dropped=… malformed=… skipped=… [kind=n …]`.
    pub fn line(&self) -> String {
        let mut s = format!(
            "packets={} frames={} dropped={} malformed={} skipped={}",
            self.packets, self.frames, self.dropped, self.malformed, self.skipped
        );
        for (k, v) in &self.by_kind {
            s.push_str(&format!(" {k}={v}"));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_of_each_kind_is_reported_once() {
        let mut c = Counters::default();
        assert!(c.malformed("truncated"));
        assert!(!c.malformed("truncated"));
        assert!(c.malformed("unknown_product"));
        assert_eq!(c.malformed, 3);
        assert_eq!(c.by_kind.get("truncated"), Some(&2));
        assert!(c.line().ends_with("truncated=2 unknown_product=1"));
    }
}
