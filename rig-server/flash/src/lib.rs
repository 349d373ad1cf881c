//! Flashing a physical board through a debug probe (probe-rs): list probes, pick one, erase,
//! program, verify, reset and run.
//!
//! The probe is a seam ([`ProbeBackend`]): [`ProbeRs`] talks to real hardware, `FakeProbes`
//! (behind the `testing` feature, like probe-rs's own `FakeProbe`) keeps a flash image in memory so
//! the selection and flashing logic is tested in CI without hardware.

#![warn(missing_docs)]

use std::fmt;
use std::path::Path;

/// The chip of the reference board.
pub const DEFAULT_CHIP: &str = "STM32F405RGTx";

/// One attached probe.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeInfo {
    /// Product name.
    pub identifier: String,
    /// USB vendor id.
    pub vendor_id: u16,
    /// USB product id.
    pub product_id: u16,
    /// Serial number, if the probe has one.
    pub serial: Option<String>,
}

impl fmt::Display for ProbeInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({:04x}:{:04x}",
            self.identifier, self.vendor_id, self.product_id
        )?;
        if let Some(s) = &self.serial {
            write!(f, ":{s}")?;
        }
        write!(f, ")")
    }
}

/// `VID:PID[:SERIAL]`, hex ids.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeSelector {
    /// Vendor id.
    pub vendor_id: u16,
    /// Product id.
    pub product_id: u16,
    /// Serial number.
    pub serial: Option<String>,
}

impl std::str::FromStr for ProbeSelector {
    type Err = FlashError;
    fn from_str(s: &str) -> Result<Self, FlashError> {
        let bad = || FlashError::BadSelector(s.to_string());
        let mut parts = s.splitn(3, ':');
        let vid = parts.next().ok_or_else(bad)?;
        let pid = parts.next().ok_or_else(bad)?;
        Ok(Self {
            vendor_id: u16::from_str_radix(vid, 16).map_err(|_| bad())?,
            product_id: u16::from_str_radix(pid, 16).map_err(|_| bad())?,
            serial: parts.next().filter(|s| !s.is_empty()).map(str::to_string),
        })
    }
}

impl ProbeSelector {
    fn matches(&self, p: &ProbeInfo) -> bool {
        self.vendor_id == p.vendor_id
            && self.product_id == p.product_id
            && self
                .serial
                .as_ref()
                .is_none_or(|s| p.serial.as_ref() == Some(s))
    }
}

/// A step of flashing, for progress bars.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Erasing sectors.
    Erase,
    /// Writing.
    Program,
    /// Reading back.
    Verify,
}

/// Progress of flashing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// A phase begins; `total` bytes if known.
    Start(Phase, Option<u64>),
    /// `bytes` more done.
    Advance(Phase, u64),
    /// A phase ended.
    Done(Phase),
}

/// Why flashing failed.
#[derive(Debug, thiserror::Error)]
pub enum FlashError {
    /// No probe attached.
    #[error(
        "no debug probe found: attach an ST-Link, J-Link or CMSIS-DAP probe (and check USB permissions / udev rules)"
    )]
    NoProbe,
    /// Several probes and no selector.
    #[error("{} probes attached, choose one with --probe VID:PID[:SERIAL]: {}", .0.len(), list(.0))]
    Ambiguous(Vec<ProbeInfo>),
    /// The selector matched nothing.
    #[error("no attached probe matches {selector}; attached: {}", list(.attached))]
    NoMatch {
        /// What was asked for.
        selector: String,
        /// What is there.
        attached: Vec<ProbeInfo>,
    },
    /// The selector does not parse.
    #[error("--probe {0:?} is not VID:PID[:SERIAL] in hex (e.g. 0483:374b)")]
    BadSelector(String),
    /// The chip name is unknown.
    #[error("unknown chip {chip:?}{}", if .suggestions.is_empty() { String::new() } else { format!("; did you mean {}?", .suggestions.join(", ")) })]
    UnknownChip {
        /// The name given.
        chip: String,
        /// Close names.
        suggestions: Vec<String>,
    },
    /// The image does not fit the chip (wrong chip or wrong image).
    #[error("{elf} does not fit {chip}: {detail} (is this the right chip and image?)")]
    WrongChip {
        /// The chip.
        chip: String,
        /// The image.
        elf: String,
        /// What did not fit.
        detail: String,
    },
    /// Read-back differs from the image.
    #[error("verification failed at {address:#010x}")]
    Verify {
        /// First differing address.
        address: u32,
    },
    /// The probe or the target failed.
    #[error("{0}")]
    Probe(String),
    /// The image could not be read.
    #[error("reading {path}: {source}")]
    Image {
        /// Path.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
}

fn list(p: &[ProbeInfo]) -> String {
    p.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Debug probes as the flashing logic sees them.
pub trait ProbeBackend {
    /// Attached probes.
    fn list(&self) -> Vec<ProbeInfo>;
    /// Check a chip name; suggestions when unknown.
    fn check_chip(&self, chip: &str) -> Result<(), FlashError>;
    /// Erase, program and verify `elf` on `chip` through `probe`, then reset and run.
    fn flash(
        &mut self,
        probe: &ProbeInfo,
        chip: &str,
        elf: &Path,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<(), FlashError>;
}

/// Pick the probe: the only one, or the one the selector names.
pub fn select_probe(
    probes: &[ProbeInfo],
    selector: Option<&ProbeSelector>,
) -> Result<ProbeInfo, FlashError> {
    if probes.is_empty() {
        return Err(FlashError::NoProbe);
    }
    match selector {
        None if probes.len() == 1 => Ok(probes[0].clone()),
        None => Err(FlashError::Ambiguous(probes.to_vec())),
        Some(sel) => {
            let hits: Vec<&ProbeInfo> = probes.iter().filter(|p| sel.matches(p)).collect();
            match hits.as_slice() {
                [one] => Ok((*one).clone()),
                [] => Err(FlashError::NoMatch {
                    selector: format!(
                        "{:04x}:{:04x}{}",
                        sel.vendor_id,
                        sel.product_id,
                        sel.serial
                            .as_deref()
                            .map(|s| format!(":{s}"))
                            .unwrap_or_default()
                    ),
                    attached: probes.to_vec(),
                }),
                _ => Err(FlashError::Ambiguous(hits.into_iter().cloned().collect())),
            }
        }
    }
}

/// Flash `elf`: check the chip, select the probe, program, verify, run. Returns the probe used.
pub fn flash(
    backend: &mut dyn ProbeBackend,
    chip: &str,
    selector: Option<&ProbeSelector>,
    elf: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<ProbeInfo, FlashError> {
    if !elf.is_file() {
        return Err(FlashError::Image {
            path: elf.display().to_string(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    backend.check_chip(chip)?;
    let probe = select_probe(&backend.list(), selector)?;
    backend.flash(&probe, chip, elf, progress)?;
    Ok(probe)
}

/// Real probes through probe-rs.
pub struct ProbeRs;

impl ProbeBackend for ProbeRs {
    fn list(&self) -> Vec<ProbeInfo> {
        probe_rs::probe::list::Lister::new()
            .list_all()
            .into_iter()
            .map(|p| ProbeInfo {
                identifier: p.identifier.clone(),
                vendor_id: p.vendor_id,
                product_id: p.product_id,
                serial: p.serial_number.clone(),
            })
            .collect()
    }

    fn check_chip(&self, chip: &str) -> Result<(), FlashError> {
        let registry = probe_rs::config::Registry::from_builtin_families();
        if registry.get_target_by_name(chip).is_ok() {
            return Ok(());
        }
        let prefix: String = chip.chars().take(9).collect();
        let mut suggestions = registry.search_chips(&prefix);
        suggestions.truncate(5);
        Err(FlashError::UnknownChip {
            chip: chip.into(),
            suggestions,
        })
    }

    fn flash(
        &mut self,
        probe: &ProbeInfo,
        chip: &str,
        elf: &Path,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<(), FlashError> {
        use probe_rs::flashing::{
            DownloadOptions, ElfLoader, ElfOptions, FlashProgress, ProgressEvent, ProgressOperation,
        };
        let selector = probe_rs::probe::DebugProbeSelector {
            vendor_id: probe.vendor_id,
            product_id: probe.product_id,
            interface: None,
            serial_number: probe.serial.clone(),
        };
        let opened = probe_rs::probe::list::Lister::new()
            .open(selector)
            .map_err(|e| FlashError::Probe(format!("opening {probe}: {e}")))?;
        let mut session = opened
            .attach(chip, probe_rs::Permissions::default())
            .map_err(|e| FlashError::Probe(format!("attaching to {chip} through {probe}: {e}")))?;
        let phase = |op: ProgressOperation| match op {
            ProgressOperation::Erase => Some(Phase::Erase),
            ProgressOperation::Program => Some(Phase::Program),
            ProgressOperation::Verify => Some(Phase::Verify),
            ProgressOperation::Fill => None,
        };
        let mut options = DownloadOptions::default();
        options.verify = true;
        options.progress = FlashProgress::new(|e| match e {
            ProgressEvent::AddProgressBar { operation, total } => {
                if let Some(p) = phase(operation) {
                    progress(Progress::Start(p, total));
                }
            }
            ProgressEvent::Progress {
                operation, size, ..
            } => {
                if let Some(p) = phase(operation) {
                    progress(Progress::Advance(p, size));
                }
            }
            ProgressEvent::Finished(operation) => {
                if let Some(p) = phase(operation) {
                    progress(Progress::Done(p));
                }
            }
            _ => {}
        });
        probe_rs::flashing::download_file_with_options(
            &mut session,
            elf,
            ElfLoader(ElfOptions::default()),
            options,
        )
        .map_err(|e| match e {
            probe_rs::flashing::FileDownloadError::Flash(f) => {
                let detail = f.to_string();
                if detail.contains("memory") || detail.contains("range") {
                    FlashError::WrongChip {
                        chip: chip.into(),
                        elf: elf.display().to_string(),
                        detail,
                    }
                } else {
                    FlashError::Probe(detail)
                }
            }
            other => FlashError::Probe(other.to_string()),
        })?;
        let mut core = session
            .core(0)
            .map_err(|e| FlashError::Probe(format!("core 0: {e}")))?;
        core.reset()
            .map_err(|e| FlashError::Probe(format!("reset and run: {e}")))?;
        Ok(())
    }
}

#[cfg(any(test, feature = "testing"))]
pub use fake::FakeProbes;

#[cfg(any(test, feature = "testing"))]
mod fake {
    use super::*;

    /// Probes that exist only in memory: a flash array per chip, so programming and verification
    /// run for real against it.
    pub struct FakeProbes {
        /// What `list` returns.
        pub probes: Vec<ProbeInfo>,
        /// Chips it knows: name, flash base, flash size.
        pub chips: Vec<(String, u32, u32)>,
        /// The flash after the last operation.
        pub flash: Vec<u8>,
        /// Corrupt the byte at this offset after programming (to test verification).
        pub fail_verify_at: Option<usize>,
        /// Whether the target was reset and started.
        pub running: bool,
    }

    impl FakeProbes {
        /// One ST-Link with an STM32F405 (1 MiB at 0x0800_0000).
        pub fn stlink() -> Self {
            Self {
                probes: vec![ProbeInfo {
                    identifier: "STLink V2".into(),
                    vendor_id: 0x0483,
                    product_id: 0x3748,
                    serial: Some("FAKE0001".into()),
                }],
                chips: vec![(DEFAULT_CHIP.into(), 0x0800_0000, 1 << 20)],
                flash: Vec::new(),
                fail_verify_at: None,
                running: false,
            }
        }
    }

    /// The loadable segments of an ELF32 little-endian image: (physical address, bytes).
    pub fn load_segments(image: &[u8]) -> Result<Vec<(u32, Vec<u8>)>, String> {
        let u16_at = |o: usize| {
            image
                .get(o..o + 2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
        };
        let u32_at = |o: usize| {
            image
                .get(o..o + 4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        };
        if image.get(..4) != Some(b"\x7fELF".as_slice()) || image.get(4) != Some(&1) {
            return Err("not an ELF32 file".into());
        }
        let phoff = u32_at(0x1c).ok_or("truncated header")? as usize;
        let phentsize = usize::from(u16_at(0x2a).ok_or("truncated header")?);
        let phnum = usize::from(u16_at(0x2c).ok_or("truncated header")?);
        let mut out = Vec::new();
        for i in 0..phnum {
            let ph = phoff + i * phentsize;
            let kind = u32_at(ph).ok_or("truncated program header")?;
            let offset = u32_at(ph + 4).ok_or("truncated program header")? as usize;
            let paddr = u32_at(ph + 12).ok_or("truncated program header")?;
            let filesz = u32_at(ph + 16).ok_or("truncated program header")? as usize;
            if kind == 1 && filesz > 0 {
                let data = image
                    .get(offset..offset + filesz)
                    .ok_or("segment past end of file")?;
                out.push((paddr, data.to_vec()));
            }
        }
        Ok(out)
    }

    impl ProbeBackend for FakeProbes {
        fn list(&self) -> Vec<ProbeInfo> {
            self.probes.clone()
        }

        fn check_chip(&self, chip: &str) -> Result<(), FlashError> {
            if self
                .chips
                .iter()
                .any(|(n, _, _)| n.eq_ignore_ascii_case(chip))
            {
                Ok(())
            } else {
                Err(FlashError::UnknownChip {
                    chip: chip.into(),
                    suggestions: self.chips.iter().map(|c| c.0.clone()).collect(),
                })
            }
        }

        fn flash(
            &mut self,
            _probe: &ProbeInfo,
            chip: &str,
            elf: &Path,
            progress: &mut dyn FnMut(Progress),
        ) -> Result<(), FlashError> {
            let (_, base, size) = self
                .chips
                .iter()
                .find(|(n, _, _)| n.eq_ignore_ascii_case(chip))
                .cloned()
                .ok_or_else(|| FlashError::UnknownChip {
                    chip: chip.into(),
                    suggestions: vec![],
                })?;
            let image = std::fs::read(elf).map_err(|source| FlashError::Image {
                path: elf.display().to_string(),
                source,
            })?;
            let segments = load_segments(&image).map_err(|detail| FlashError::WrongChip {
                chip: chip.into(),
                elf: elf.display().to_string(),
                detail,
            })?;
            for (addr, data) in &segments {
                let end = u64::from(*addr) + data.len() as u64;
                if *addr < base || end > u64::from(base) + u64::from(size) {
                    return Err(FlashError::WrongChip {
                        chip: chip.into(),
                        elf: elf.display().to_string(),
                        detail: format!(
                            "segment {addr:#010x}..{end:#010x} is outside flash {base:#010x}+{size:#x}"
                        ),
                    });
                }
            }
            progress(Progress::Start(Phase::Erase, Some(u64::from(size))));
            self.flash = vec![0xff; size as usize];
            progress(Progress::Advance(Phase::Erase, u64::from(size)));
            progress(Progress::Done(Phase::Erase));
            let total: u64 = segments.iter().map(|(_, d)| d.len() as u64).sum();
            progress(Progress::Start(Phase::Program, Some(total)));
            for (addr, data) in &segments {
                let off = (addr - base) as usize;
                self.flash[off..off + data.len()].copy_from_slice(data);
                progress(Progress::Advance(Phase::Program, data.len() as u64));
            }
            progress(Progress::Done(Phase::Program));
            if let Some(b) = self.fail_verify_at.and_then(|at| self.flash.get_mut(at)) {
                *b ^= 0xff;
            }
            progress(Progress::Start(Phase::Verify, Some(total)));
            for (addr, data) in &segments {
                let off = (addr - base) as usize;
                if let Some(i) = (0..data.len()).find(|&i| self.flash[off + i] != data[i]) {
                    return Err(FlashError::Verify {
                        address: addr + i as u32,
                    });
                }
                progress(Progress::Advance(Phase::Verify, data.len() as u64));
            }
            progress(Progress::Done(Phase::Verify));
            self.running = true;
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The real backend without hardware: probe-rs's built-in chip list knows the board's chip,
    /// a mistyped name is refused with close names, and listing probes on a host with none
    /// gives an empty list rather than an error.
    #[test]
    fn probe_rs_knows_the_chip_and_suggests_for_a_typo() {
        let real = ProbeRs;
        real.check_chip("STM32F405RGTx").unwrap();
        match real.check_chip("STM32F405RGXX") {
            Err(FlashError::UnknownChip { chip, suggestions }) => {
                assert_eq!(chip, "STM32F405RGXX");
                assert!(
                    suggestions.iter().any(|s| s.starts_with("STM32F405")),
                    "{suggestions:?}"
                );
            }
            other => panic!("a mistyped chip must be refused by name: {other:?}"),
        }
        let probes = real.list();
        assert!(
            probes.iter().all(|p| !p.identifier.is_empty()),
            "{probes:?}"
        );
    }

    fn probe(serial: &str) -> ProbeInfo {
        ProbeInfo {
            identifier: "STLink V2".into(),
            vendor_id: 0x0483,
            product_id: 0x3748,
            serial: Some(serial.into()),
        }
    }

    /// A minimal ELF32 with one PT_LOAD segment at `addr`.
    fn elf(addr: u32, payload: &[u8]) -> Vec<u8> {
        let mut e = vec![0u8; 52 + 32];
        e[..4].copy_from_slice(b"\x7fELF");
        e[4] = 1; // ELFCLASS32
        e[5] = 1; // little endian
        e[0x1c..0x20].copy_from_slice(&52u32.to_le_bytes());
        e[0x2a..0x2c].copy_from_slice(&32u16.to_le_bytes());
        e[0x2c..0x2e].copy_from_slice(&1u16.to_le_bytes());
        let ph = 52;
        e[ph..ph + 4].copy_from_slice(&1u32.to_le_bytes());
        e[ph + 4..ph + 8].copy_from_slice(&84u32.to_le_bytes());
        e[ph + 12..ph + 16].copy_from_slice(&addr.to_le_bytes());
        e[ph + 16..ph + 20].copy_from_slice(&(payload.len() as u32).to_le_bytes());
        e.extend_from_slice(payload);
        e
    }

    fn write_elf(dir: &tempfile::TempDir, addr: u32, payload: &[u8]) -> std::path::PathBuf {
        let p = dir.path().join("image.elf");
        std::fs::write(&p, elf(addr, payload)).unwrap();
        p
    }

    #[test]
    fn flashes_erases_programs_verifies_and_runs() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_elf(&dir, 0x0800_0000, b"hello, board");
        let mut fake = FakeProbes::stlink();
        let mut events = Vec::new();
        let used = flash(&mut fake, DEFAULT_CHIP, None, &path, &mut |e| {
            events.push(e)
        })
        .unwrap();
        assert_eq!(used.serial.as_deref(), Some("FAKE0001"));
        assert_eq!(&fake.flash[..12], b"hello, board");
        assert_eq!(fake.flash[12], 0xff, "erased flash beyond the image");
        assert!(fake.running);
        for p in [Phase::Erase, Phase::Program, Phase::Verify] {
            assert!(
                events.contains(&Progress::Done(p)),
                "{p:?} missing from {events:?}"
            );
        }
    }

    #[test]
    fn no_probe_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_elf(&dir, 0x0800_0000, b"x");
        let mut fake = FakeProbes {
            probes: vec![],
            ..FakeProbes::stlink()
        };
        let e = flash(&mut fake, DEFAULT_CHIP, None, &path, &mut |_| {}).unwrap_err();
        assert!(matches!(e, FlashError::NoProbe), "{e}");
        assert!(e.to_string().contains("no debug probe"));
    }

    #[test]
    fn several_probes_need_a_selector() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_elf(&dir, 0x0800_0000, b"x");
        let mut fake = FakeProbes {
            probes: vec![probe("A1"), probe("B2")],
            ..FakeProbes::stlink()
        };
        let e = flash(&mut fake, DEFAULT_CHIP, None, &path, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("--probe"), "{e}");
        let sel: ProbeSelector = "0483:3748:B2".parse().unwrap();
        let used = flash(&mut fake, DEFAULT_CHIP, Some(&sel), &path, &mut |_| {}).unwrap();
        assert_eq!(used.serial.as_deref(), Some("B2"));
        let sel: ProbeSelector = "1366:0101".parse().unwrap();
        let e = flash(&mut fake, DEFAULT_CHIP, Some(&sel), &path, &mut |_| {}).unwrap_err();
        assert!(matches!(e, FlashError::NoMatch { .. }), "{e}");
    }

    #[test]
    fn wrong_chip_and_bad_selector_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_elf(&dir, 0x0800_0000, b"x");
        let mut fake = FakeProbes::stlink();
        let e = flash(&mut fake, "STM32F103C8", None, &path, &mut |_| {}).unwrap_err();
        assert!(matches!(e, FlashError::UnknownChip { .. }), "{e}");
        // An image linked for another chip's memory map does not fit.
        let path = write_elf(&dir, 0x2000_0000, b"x");
        let e = flash(&mut fake, DEFAULT_CHIP, None, &path, &mut |_| {}).unwrap_err();
        assert!(matches!(e, FlashError::WrongChip { .. }), "{e}");
        assert!("0483".parse::<ProbeSelector>().is_err());
        assert!("zz:11".parse::<ProbeSelector>().is_err());
    }

    #[test]
    fn verification_catches_a_bad_write() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_elf(&dir, 0x0800_0000, b"abcdef");
        let mut fake = FakeProbes {
            fail_verify_at: Some(3),
            ..FakeProbes::stlink()
        };
        let e = flash(&mut fake, DEFAULT_CHIP, None, &path, &mut |_| {}).unwrap_err();
        assert!(
            matches!(
                e,
                FlashError::Verify {
                    address: 0x0800_0003
                }
            ),
            "{e}"
        );
        assert!(
            !fake.running,
            "a board that failed verification must not be started"
        );
    }
}
