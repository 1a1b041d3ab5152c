//! Opening serial devices and pseudo-terminals, with safe `rustix` calls (the workspace
//! forbids `unsafe`).
//!
//! * [`open_raw`] opens a tty (a USB CDC-ACM port such as the Arduino Due's
//!   `/dev/ttyACM0`, a UART, or a pty slave) in raw mode: no echo, no line editing, no
//!   CR/LF translation, 8 data bits, reads returning after at most 100 ms
//!   (`VMIN = 0`, `VTIME = 1`) so reader threads can notice shutdown.
//! * [`Pty`] opens a pseudo-terminal pair (`posix_openpt`, `grantpt`, `unlockpt`,
//!   `ptsname`): the firmware emulator owns the master, the driver opens the slave's path
//!   exactly as it would open real hardware.

use std::fs::{File, OpenOptions};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use rustix::termios::{self, OptionalActions, SpecialCodeIndex};

use crate::error::{Error, Result};

fn set_raw(f: &File, baud: Option<u32>, what: &str) -> Result<()> {
    let mut t = termios::tcgetattr(f)
        .map_err(|e| Error::io(format!("reading the terminal settings of {what}"), e.into()))?;
    t.make_raw();
    t.special_codes[SpecialCodeIndex::VMIN] = 0;
    t.special_codes[SpecialCodeIndex::VTIME] = 1;
    if let Some(b) = baud {
        t.set_speed(b)
            .map_err(|e| Error::config("rig.controller.baud", format!("{b}: {e}")))?;
    }
    termios::tcsetattr(f, OptionalActions::Now, &t)
        .map_err(|e| Error::io(format!("setting {what} to raw mode"), e.into()))?;
    Ok(())
}

/// Open the tty at `path` read-write in raw mode at `baud` (ignored by USB CDC-ACM
/// ports and ptys, which accept any rate).
pub fn open_raw(path: &Path, baud: u32) -> Result<File> {
    let f = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(rustix::fs::OFlags::NOCTTY.bits() as i32)
        .open(path)
        .map_err(|e| {
            Error::io(
                format!("opening the rig controller's port {}", path.display()),
                e,
            )
        })?;
    set_raw(&f, Some(baud), &path.display().to_string())?;
    Ok(f)
}

/// A pseudo-terminal pair: the master end, and the slave's path for the other side.
#[derive(Debug)]
pub struct Pty {
    /// The master end (read what the slave's user writes, write what it reads).
    pub master: File,
    /// The slave end, held open so the master never sees a hang-up while the driver
    /// reopens it; raw mode is set on it.
    pub slave: File,
    /// The slave's device path, e.g. `/dev/pts/7`.
    pub slave_path: PathBuf,
}

impl Pty {
    /// Open a new pty pair in raw mode.
    pub fn open() -> Result<Pty> {
        use rustix::pty::{OpenptFlags, grantpt, openpt, ptsname, unlockpt};
        let io = |what: &str, e: rustix::io::Errno| Error::io(format!("pty: {what}"), e.into());
        let master = openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
            .map_err(|e| io("posix_openpt", e))?;
        grantpt(&master).map_err(|e| io("grantpt", e))?;
        unlockpt(&master).map_err(|e| io("unlockpt", e))?;
        let name = ptsname(&master, Vec::new()).map_err(|e| io("ptsname", e))?;
        let slave_path = PathBuf::from(
            name.into_string()
                .map_err(|_| Error::Controller("pty slave name is not UTF-8".into()))?,
        );
        let slave = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(rustix::fs::OFlags::NOCTTY.bits() as i32)
            .open(&slave_path)
            .map_err(|e| Error::io(format!("opening pty slave {}", slave_path.display()), e))?;
        set_raw(&slave, None, &slave_path.display().to_string())?;
        Ok(Pty {
            master: File::from(master),
            slave,
            slave_path,
        })
    }
}
