//! What Linux tells of a process in `/proc/PID/status`: its resident set (`VmRSS`) and the
//! peak of it (`VmHWM`). Elsewhere (no `/proc`) every reading is `None`.
//!
//! The one reader of those fields: a fault run samples its nodes' memory with it, the soak
//! tests and `robosync bench sim` their own (`std::process::id()`).

/// The `kB` field `field` (without its colon, e.g. `"VmRSS"`) of `/proc/<pid>/status`, in
/// bytes; `None` when the file or the field is not there or does not parse.
pub fn status_bytes(pid: u32, field: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kib: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// The resident set of process `pid` now (`VmRSS`), bytes.
pub fn vm_rss_bytes(pid: u32) -> Option<u64> {
    status_bytes(pid, "VmRSS")
}

/// The peak resident set of process `pid` (`VmHWM`), bytes.
pub fn vm_hwm_bytes(pid: u32) -> Option<u64> {
    status_bytes(pid, "VmHWM")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;

    #[test]
    #[cfg(target_os = "linux")]
    fn this_process_has_a_resident_set_within_its_peak() {
        let pid = std::process::id();
        let rss = vm_rss_bytes(pid).unwrap();
        assert!(rss > 0 && rss % 1024 == 0, "{rss}");
        assert!(vm_hwm_bytes(pid).unwrap() >= rss);
        assert_eq!(status_bytes(pid, "NoSuchField"), None);
        // A prefix of a field is not the field.
        assert_eq!(status_bytes(pid, "VmR"), None);
    }

    #[test]
    fn a_process_that_is_not_there_has_no_reading() {
        assert_eq!(vm_rss_bytes(u32::MAX), None);
    }
}
