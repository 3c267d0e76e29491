//! The CLI's one way of talking to the user: standard output that a closed pipe does not
//! break (`robosync … | head`), usage errors (exit status 2 with the fix), atomic file
//! writes, and the stop flag that Ctrl-C and SIGTERM set.

use anyhow::Context;
use std::fmt;
use std::io::{self, Write};
use std::path::Path;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

/// Exit status for a scenario or argument the user must fix.
pub const EXIT_USAGE: u8 = 2;

/// Writes to stdout through `f`; a closed pipe is not an error (the reader has seen enough).
pub fn emit(f: impl FnOnce(&mut dyn Write) -> io::Result<()>) -> anyhow::Result<()> {
    let stdout = io::stdout();
    let mut w = io::BufWriter::new(stdout.lock());
    match f(&mut w).and_then(|()| w.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
    }
}

/// One line on stdout (see [`emit`]); the `outln!` macro formats it.
pub fn line(args: fmt::Arguments<'_>) -> anyhow::Result<()> {
    emit(|w| writeln!(w, "{args}"))
}

/// Text on stdout without a newline (see [`emit`]); the `out!` macro formats it.
pub fn text(args: fmt::Arguments<'_>) -> anyhow::Result<()> {
    emit(|w| write!(w, "{args}"))
}

/// `print!` that a closed pipe does not break; evaluates to `anyhow::Result<()>`.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::ui::text(format_args!($($arg)*))
    };
}

/// `println!` that a closed pipe does not break; evaluates to `anyhow::Result<()>`.
macro_rules! outln {
    () => {
        $crate::ui::line(format_args!(""))
    };
    ($($arg:tt)*) => {
        $crate::ui::line(format_args!($($arg)*))
    };
}

/// An argument, scenario, key or file the user must fix: `main` prints `error: <message>`
/// and exits with [`EXIT_USAGE`].
#[derive(Debug)]
pub struct UsageError(pub String);

impl fmt::Display for UsageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Why a file could not be read, in a user's words (without Rust's "(os error 2)").
pub fn io_reason(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file (check the path; `robosync run --help` \
                                          lists the presets)"
            .to_string(),
        std::io::ErrorKind::PermissionDenied => "permission denied".to_string(),
        std::io::ErrorKind::IsADirectory => "it is a folder, not a file".to_string(),
        std::io::ErrorKind::InvalidData => "it is not UTF-8 text".to_string(),
        _ => e.to_string(),
    }
}

/// A [`UsageError`] as an error to return.
pub fn usage(msg: impl fmt::Display) -> anyhow::Error {
    anyhow::Error::new(UsageError(msg.to_string()))
}

/// The exit status of a command's result: 0, [`EXIT_USAGE`] after a usage error (its
/// message on stderr), 1 after any other error (its chain on stderr).
pub fn exit_status(result: anyhow::Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => match e.downcast_ref::<UsageError>() {
            Some(u) => {
                eprintln!("error: {u}");
                ExitCode::from(EXIT_USAGE)
            }
            None => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        },
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder renamed into place:
/// a reader sees the old file or the whole new one, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut builder = tempfile::Builder::new();
    builder.prefix(".robosync-");
    // The mode a plain `File::create` gives (0666 less the umask), not tempfile's 0600.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder
        .tempfile_in(dir)
        .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
    tmp.write_all(bytes)
        .and_then(|()| tmp.as_file().sync_all())
        .with_context(|| format!("writing {}", tmp.path().display()))?;
    tmp.persist(path)
        .with_context(|| format!("renaming into {}", path.display()))?;
    Ok(())
}

static STOP: AtomicBool = AtomicBool::new(false);

/// The process's stop flag: set by Ctrl-C and SIGTERM (the handler is installed on the first
/// call). Nodes, the fleet and the network attacker poll it to stop their robots cleanly.
pub fn stop_flag() -> anyhow::Result<&'static AtomicBool> {
    match ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst)) {
        Ok(()) | Err(ctrlc::Error::MultipleHandlers) => Ok(&STOP),
        Err(e) => Err(anyhow::Error::new(e).context("installing the Ctrl-C/SIGTERM handler")),
    }
}

/// Runs a command body that reports success as `()`: exit status 0, or its error (a usage
/// error among them) for [`exit_status`].
pub fn with_usage_errors(f: impl FnOnce() -> anyhow::Result<()>) -> anyhow::Result<ExitCode> {
    f().map(|()| ExitCode::SUCCESS)
}
