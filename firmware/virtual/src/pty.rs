//! A pseudo-terminal in raw mode, so every byte crosses it untouched.

use std::fs::File;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};

use crate::error::{Context, Result};
use nix::fcntl::OFlag;
use nix::pty::{PtyMaster, grantpt, posix_openpt, ptsname_r, unlockpt};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

/// A pty master with its slave held open and set raw.
pub struct Pty {
    master: PtyMaster,
    slave: OwnedFd,
    slave_path: PathBuf,
}

/// Put a terminal in raw mode: no CR/NL translation, no echo, no signals, 8 bits.
fn make_raw(fd: impl AsFd) -> Result<()> {
    let mut t = tcgetattr(&fd).context("tcgetattr")?;
    cfmakeraw(&mut t);
    tcsetattr(&fd, SetArg::TCSANOW, &t).context("tcsetattr")?;
    Ok(())
}

impl Pty {
    /// A new pty, both ends raw.
    pub fn open() -> Result<Self> {
        let master = posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY).context("posix_openpt")?;
        grantpt(&master).context("grantpt")?;
        unlockpt(&master).context("unlockpt")?;
        let slave_path = PathBuf::from(ptsname_r(&master).context("ptsname_r")?);
        let slave: OwnedFd = open_tty(&slave_path)?.into();
        // The line discipline sits on the slave side; the master's settings are the same
        // object on Linux, but setting both costs nothing and holds on other kernels.
        make_raw(&slave)?;
        make_raw(&master)?;
        Ok(Self {
            master,
            slave,
            slave_path,
        })
    }

    /// The device the host opens.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Reader and writer on the master, and the slave descriptor to hold until the peer is in.
    pub fn into_parts(self) -> Result<(File, File, OwnedFd)> {
        let read: OwnedFd = self
            .master
            .as_fd()
            .try_clone_to_owned()
            .context("dup of the pty master")?;
        let write = OwnedFd::from(self.master);
        Ok((File::from(read), File::from(write), self.slave))
    }
}

/// Open a tty for reading and writing without making it our controlling terminal.
pub fn open_tty(path: &Path) -> Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(OFlag::O_NOCTTY.bits())
        .open(path)
        .with_context(|| format!("opening {}", path.display()))
}

#[cfg(test)]
mod tests {
    use std::io::{Read, Write};

    use super::*;

    fn read_exactly(f: &mut File, n: usize) -> Vec<u8> {
        let mut got = vec![0u8; n];
        f.read_exact(&mut got).unwrap();
        got
    }

    #[test]
    fn every_byte_value_crosses_both_ways_untouched() {
        let pty = Pty::open().unwrap();
        let mut peer = open_tty(pty.slave_path()).unwrap();
        let (mut from_host, mut to_host, _keep) = pty.into_parts().unwrap();
        // CR, NL, NUL, DEL, ^C, ^D, ^S/^Q and the high half are what a cooked tty would eat.
        let all: Vec<u8> = (0..=255u8).chain([0x0d, 0x0a, 0x00, 0x0d, 0x0a]).collect();
        peer.write_all(&all).unwrap();
        assert_eq!(read_exactly(&mut from_host, all.len()), all, "peer → board");
        to_host.write_all(&all).unwrap();
        assert_eq!(read_exactly(&mut peer, all.len()), all, "board → peer");
    }
}
