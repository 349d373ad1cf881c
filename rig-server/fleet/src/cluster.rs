//! A throwaway PostgreSQL: `initdb` into a temporary directory, `pg_ctl start` on a free
//! loopback port, `pg_ctl stop` when dropped. For the fleet's tests and for trying the fleet on
//! one machine; never for a lab's data (it trusts every local connection and skips fsync).
//!
//! PostgreSQL refuses to run as root: as root the cluster's directory is given to `nobody` and
//! every PostgreSQL program runs through `runuser -u nobody`.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use nix::errno::Errno;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use crate::FleetError;

/// How a TLS cluster admits TCP clients.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Auth {
    /// Anyone over TLS.
    Trust,
    /// A client certificate from the test CA, for the user it names.
    Cert,
}

/// A running throwaway cluster.
pub struct Cluster {
    dir: tempfile::TempDir,
    bin: PathBuf,
    port: u16,
    as_nobody: bool,
}

fn fail(what: impl Into<String>) -> FleetError {
    FleetError::Cluster(what.into())
}

/// The directory of PostgreSQL's server programs: where `initdb` is on `PATH`, else the
/// newest `/usr/lib/postgresql/*/bin` (Debian's layout, which keeps them off `PATH`).
pub fn bin_dir() -> Option<PathBuf> {
    let on_path = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p).find(|d| d.join("initdb").is_file() && d.join("pg_ctl").is_file())
    });
    on_path.or_else(|| {
        let mut dirs: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
            .ok()?
            .filter_map(|e| {
                let e = e.ok()?;
                let v: u32 = e.file_name().to_str()?.parse().ok()?;
                let bin = e.path().join("bin");
                bin.join("initdb").is_file().then_some((v, bin))
            })
            .collect();
        dirs.sort();
        dirs.pop().map(|(_, d)| d)
    })
}

fn nobody_ids() -> Option<(u32, u32)> {
    let passwd = std::fs::read_to_string("/etc/passwd").ok()?;
    let line = passwd.lines().find(|l| l.starts_with("nobody:"))?;
    let mut f = line.split(':').skip(2);
    Some((f.next()?.parse().ok()?, f.next()?.parse().ok()?))
}

fn free_port() -> Result<u16, FleetError> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| fail(format!("port: {e}")))?;
    l.local_addr()
        .map(|a| a.port())
        .map_err(|e| fail(format!("port: {e}")))
}

impl Cluster {
    /// `initdb` and start a cluster; its superuser is `hilrig`, trusted on loopback.
    pub fn start() -> Result<Self, FleetError> {
        Self::start_with(None)
    }

    /// [`Cluster::start`] that speaks TLS only: a CA made here ([`Cluster::ca_file`]) signs the
    /// server's certificate for `127.0.0.1`, and `pg_hba.conf` admits TCP connections over TLS
    /// alone. [`Cluster::other_ca_file`] is a second CA that signed nothing.
    pub fn start_tls() -> Result<Self, FleetError> {
        Self::start_with(Some(Auth::Trust))
    }

    /// [`Cluster::start_tls`] that admits a TCP client only by a certificate the test CA signed
    /// for the user `hilrig` (`hostssl … cert`): [`Cluster::client_cert`] gives one and its key.
    pub fn start_tls_client_certs() -> Result<Self, FleetError> {
        Self::start_with(Some(Auth::Cert))
    }

    fn start_with(tls: Option<Auth>) -> Result<Self, FleetError> {
        let bin = bin_dir().ok_or_else(|| {
            fail(
                "no PostgreSQL server programs (initdb, pg_ctl) on PATH or under \
                 /usr/lib/postgresql; install Debian's `postgresql` package (`cargo xtask \
                 provision` does)",
            )
        })?;
        let as_nobody = std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0);
        let dir = tempfile::Builder::new()
            .prefix("hilrig-pg-")
            .tempdir()
            .map_err(|e| fail(format!("temporary directory: {e}")))?;
        if as_nobody {
            let (uid, gid) = nobody_ids().ok_or_else(|| fail("no user `nobody` to run it as"))?;
            std::os::unix::fs::chown(dir.path(), Some(uid), Some(gid))
                .map_err(|e| fail(format!("giving {} to nobody: {e}", dir.path().display())))?;
        }
        let mut c = Self {
            dir,
            bin,
            port: 0,
            as_nobody,
        };
        let data = c.data();
        c.pg("initdb", |cmd| {
            cmd.arg("-D").arg(&data).args([
                "-U",
                "hilrig",
                "--auth=trust",
                "-E",
                "UTF8",
                "--no-sync",
            ]);
        })?;
        if let Some(auth) = tls {
            c.enable_tls(auth)?;
        }
        let mut last = None;
        for _ in 0..3 {
            c.port = free_port()?;
            match c.ctl("start") {
                Ok(()) => return Ok(c),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or_else(|| fail("pg_ctl start failed")))
    }

    /// The CA that signed the server's certificate (TLS clusters).
    pub fn ca_file(&self) -> PathBuf {
        self.dir.path().join("ca.crt")
    }

    /// A CA that signed nothing of this cluster's (TLS clusters).
    pub fn other_ca_file(&self) -> PathBuf {
        self.dir.path().join("other-ca.crt")
    }

    /// A client certificate for the user `hilrig`, signed by [`Cluster::ca_file`]'s CA, and its
    /// key (mode 0600), for [`Cluster::start_tls_client_certs`]; `other`: the same, signed by
    /// [`Cluster::other_ca_file`]'s CA.
    pub fn client_cert(&self, other: bool) -> (PathBuf, PathBuf) {
        let stem = if other { "other-client" } else { "client" };
        let dir = self.dir.path();
        (
            dir.join(format!("{stem}.crt")),
            dir.join(format!("{stem}.key")),
        )
    }

    /// Sign a certificate for `cn` with the CA `ca` (`ca.crt`/`ca.key` in the cluster's
    /// directory), for `usage`: `stem.crt` and `stem.key` (0600).
    fn issue(&self, stem: &str, cn: &str, ca: &str, ext: &str) -> Result<(), FleetError> {
        let dir = self.dir.path();
        let (key, csr, crt, extfile) = (
            format!("{stem}.key"),
            format!("{stem}.csr"),
            format!("{stem}.crt"),
            format!("{stem}.ext"),
        );
        std::fs::write(dir.join(&extfile), ext).map_err(|e| fail(format!("{extfile}: {e}")))?;
        let subj = format!("/CN={cn}");
        self.openssl(&[
            "req", "-newkey", "rsa:2048", "-nodes", "-subj", &subj, "-keyout", &key, "-out", &csr,
        ])?;
        let (ca_crt, ca_key) = (format!("{ca}.crt"), format!("{ca}.key"));
        self.openssl(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            &ca_crt,
            "-CAkey",
            &ca_key,
            "-CAcreateserial",
            "-days",
            "2",
            "-out",
            &crt,
            "-extfile",
            &extfile,
        ])?;
        std::fs::set_permissions(
            dir.join(&key),
            std::os::unix::fs::PermissionsExt::from_mode(0o600),
        )
        .map_err(|e| fail(format!("{key}: {e}")))
    }

    fn openssl(&self, args: &[&str]) -> Result<(), FleetError> {
        let out = Command::new("openssl")
            .args(args)
            .current_dir(self.dir.path())
            .output()
            .map_err(|e| fail(format!("running openssl (Debian's `openssl`): {e}")))?;
        if !out.status.success() {
            return Err(fail(format!(
                "openssl {}: {}",
                args.join(" "),
                String::from_utf8_lossy(&out.stderr)
            )));
        }
        Ok(())
    }

    /// Certificates, the server's TLS settings, and a `pg_hba.conf` that refuses plain TCP.
    fn enable_tls(&self, auth: Auth) -> Result<(), FleetError> {
        let dir = self.dir.path();
        for (key, crt, cn) in [
            ("ca.key", "ca.crt", "hilrig test CA"),
            ("other-ca.key", "other-ca.crt", "hilrig other CA"),
        ] {
            let subj = format!("/CN={cn}");
            self.openssl(&[
                "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", &subj,
                "-keyout", key, "-out", crt,
            ])?;
        }
        let ext = "subjectAltName=IP:127.0.0.1\nbasicConstraints=CA:FALSE\n\
                   keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n";
        self.issue("server", "127.0.0.1", "ca", ext)?;
        if auth == Auth::Cert {
            let ext = "basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n\
                       extendedKeyUsage=clientAuth\n";
            self.issue("client", "hilrig", "ca", ext)?;
            self.issue("other-client", "hilrig", "other-ca", ext)?;
        }
        let key = dir.join("server.key");
        std::fs::set_permissions(&key, std::os::unix::fs::PermissionsExt::from_mode(0o600))
            .map_err(|e| fail(format!("server.key: {e}")))?;
        if self.as_nobody {
            let (uid, gid) = nobody_ids().ok_or_else(|| fail("no user `nobody`"))?;
            for f in ["server.key", "server.crt", "ca.crt"] {
                std::os::unix::fs::chown(dir.join(f), Some(uid), Some(gid))
                    .map_err(|e| fail(format!("{f}: {e}")))?;
            }
        }
        let mut conf = format!(
            "\nssl = on\nssl_cert_file = '{}'\nssl_key_file = '{}'\n",
            dir.join("server.crt").display(),
            key.display()
        );
        let method = match auth {
            Auth::Trust => "trust",
            Auth::Cert => {
                conf.push_str(&format!(
                    "ssl_ca_file = '{}'\n",
                    dir.join("ca.crt").display()
                ));
                "cert"
            }
        };
        let data = self.data();
        let mut pgconf = std::fs::OpenOptions::new()
            .append(true)
            .open(data.join("postgresql.conf"))
            .map_err(|e| fail(format!("postgresql.conf: {e}")))?;
        std::io::Write::write_all(&mut pgconf, conf.as_bytes())
            .map_err(|e| fail(format!("postgresql.conf: {e}")))?;
        std::fs::write(
            data.join("pg_hba.conf"),
            format!("local all all trust\nhostssl all all 127.0.0.1/32 {method}\n"),
        )
        .map_err(|e| fail(format!("pg_hba.conf: {e}")))
    }

    fn data(&self) -> PathBuf {
        self.dir.path().join("data")
    }

    /// The server's log.
    pub fn log(&self) -> PathBuf {
        self.dir.path().join("postgres.log")
    }

    fn pg(&self, program: &str, args: impl FnOnce(&mut Command)) -> Result<(), FleetError> {
        let path = self.bin.join(program);
        let mut cmd = if self.as_nobody {
            let mut c = Command::new("runuser");
            c.args(["-u", "nobody", "--"]).arg(&path);
            c
        } else {
            Command::new(&path)
        };
        args(&mut cmd);
        let out = cmd
            .current_dir(self.dir.path())
            .output()
            .map_err(|e| fail(format!("running {}: {e}", path.display())))?;
        if !out.status.success() {
            let log = std::fs::read_to_string(self.log()).unwrap_or_default();
            return Err(fail(format!(
                "{program} failed ({}): {}{}\n{}",
                out.status,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr),
                tail(&log, 20)
            )));
        }
        Ok(())
    }

    fn ctl(&self, action: &str) -> Result<(), FleetError> {
        let data = self.data();
        let log = self.log();
        let options = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200",
            self.port,
            self.dir.path().display()
        );
        self.pg("pg_ctl", |cmd| {
            cmd.arg("-D")
                .arg(&data)
                .arg("-l")
                .arg(&log)
                .args(["-w", "-t", "60"]);
            if action != "stop" {
                cmd.arg("-o").arg(&options);
            }
            cmd.args(["-m", "fast", action]);
        })
    }

    /// `postgres://hilrig@127.0.0.1:PORT/postgres`.
    pub fn url(&self) -> String {
        format!("postgres://hilrig@127.0.0.1:{}/postgres", self.port)
    }

    /// Stop the server (clients see their connections close).
    pub fn stop(&self) -> Result<(), FleetError> {
        self.ctl("stop")
    }

    /// Start it again on the same port, with the same data.
    pub fn start_again(&self) -> Result<(), FleetError> {
        self.ctl("start")
    }

    /// The cluster's directory.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Every process of the server: the postmaster (from `postmaster.pid`) and its children.
    fn processes(&self) -> Result<Vec<u32>, FleetError> {
        let pidfile = self.data().join("postmaster.pid");
        let text = std::fs::read_to_string(&pidfile)
            .map_err(|e| fail(format!("reading {}: {e}", pidfile.display())))?;
        let master: u32 = text
            .lines()
            .next()
            .and_then(|l| l.trim().parse().ok())
            .ok_or_else(|| fail(format!("{} names no process", pidfile.display())))?;
        let mut all = vec![master];
        for entry in std::fs::read_dir("/proc").map_err(|e| fail(format!("/proc: {e}")))? {
            let Ok(entry) = entry else { continue };
            let Some(pid) = entry
                .file_name()
                .to_str()
                .and_then(|n| n.parse::<u32>().ok())
            else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
                continue;
            };
            // pid (comm) state ppid ...: the comm may hold spaces, so read after its ')'.
            let ppid = stat
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.split_whitespace().nth(1))
                .and_then(|p| p.parse::<u32>().ok());
            if ppid == Some(master) {
                all.push(pid);
            }
        }
        Ok(all)
    }

    /// Signal every process of the server. A backend may exit between the listing and the
    /// signal, which is no failure. To stop, the postmaster goes first, so it forks nothing
    /// new, and its children are listed again until no new one appears; to go on, the
    /// children go first.
    fn signal_all(&self, signal: Signal) -> Result<(), FleetError> {
        let send = |pid: u32| match kill(Pid::from_raw(pid as i32), signal) {
            Ok(()) | Err(Errno::ESRCH) => Ok(()),
            Err(e) => Err(fail(format!("kill -{signal} {pid}: {e}"))),
        };
        let master = self.processes()?[0];
        if signal == Signal::SIGSTOP {
            send(master)?;
        }
        let mut done = vec![master];
        loop {
            let fresh: Vec<u32> = self
                .processes()?
                .into_iter()
                .filter(|p| !done.contains(p))
                .collect();
            if fresh.is_empty() {
                break;
            }
            for pid in fresh {
                send(pid)?;
                done.push(pid);
            }
        }
        if signal != Signal::SIGSTOP {
            send(master)?;
        }
        Ok(())
    }

    /// Freeze the server (SIGSTOP to each of its processes): connections stay open and the
    /// kernel still acknowledges what clients send, but nothing answers, as when a database
    /// host hangs.
    pub fn freeze(&self) -> Result<(), FleetError> {
        self.signal_all(Signal::SIGSTOP)
    }

    /// Let a frozen server go on (SIGCONT).
    pub fn thaw(&self) -> Result<(), FleetError> {
        self.signal_all(Signal::SIGCONT)
    }
}

fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // A frozen server (a test that failed before thawing it) cannot stop.
        let _ = self.thaw();
        let data = self.data();
        let _ = self.pg("pg_ctl", |cmd| {
            cmd.arg("-D")
                .arg(&data)
                .args(["-m", "immediate", "-w", "stop"]);
        });
    }
}
