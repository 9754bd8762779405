//! The site's PKI (`site-server certs`): one CA per site, the server's certificate (its
//! SANs are the names robots dial), and one certificate per robot and per viewer whose
//! common name is the robot id or viewer name. Zenoh's mutual TLS authenticates a session
//! by it and the server's ACL ([`crate::acl`]) authorises keys by that common name.
//!
//! Layout of a PKI directory (keys are written mode 0600, certificates 0644):
//! `ca.pem`, `ca.key`, `server.pem`, `server.key`, `robots/{id}.pem|key`,
//! `viewers/{name}.pem|key`. ECDSA P-256 keys, signed with ring (the one provider).

use std::io::Write as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::{Path, PathBuf};

use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose};
use sitetrack_common::TlsFiles;
use sitetrack_proto::Id;

/// A PKI operation failed.
#[derive(Debug, thiserror::Error)]
pub enum CertError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What the system said.
        source: std::io::Error,
    },
    /// rcgen refused (a bad SAN, say).
    #[error("certificate: {0}")]
    Rcgen(#[from] rcgen::Error),
    /// The directory holds no CA yet, or already holds one.
    #[error("{0}")]
    State(String),
    /// A certificate file that does not parse.
    #[error("{path}: not a PEM certificate")]
    Parse {
        /// The file.
        path: String,
    },
}

/// Who a leaf certificate is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Holder {
    /// A robot: may publish its own keys.
    Robot,
    /// A viewer: may subscribe, never publish.
    Viewer,
}

impl Holder {
    fn dir(self) -> &'static str {
        match self {
            Holder::Robot => "robots",
            Holder::Viewer => "viewers",
        }
    }
}

/// A PKI directory.
#[derive(Debug, Clone)]
pub struct Pki {
    dir: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CertError + '_ {
    move |source| CertError::Io { path: path.display().to_string(), source }
}

/// Writes `text` to `path` with `mode`, through a temporary file renamed into place (a
/// crash never leaves half a key).
pub(crate) fn write_file(path: &Path, text: &str, mode: u32) -> Result<(), CertError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    let tmp = path.with_extension("tmp");
    let _ = std::fs::remove_file(&tmp);
    let mut f = std::fs::OpenOptions::new().write(true).create_new(true).mode(mode).open(&tmp).map_err(io(&tmp))?;
    f.write_all(text.as_bytes()).and_then(|()| f.sync_all()).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn read(path: &Path) -> Result<String, CertError> {
    std::fs::read_to_string(path).map_err(io(path))
}

fn validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    // A little slack for clocks behind the issuer's.
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now + time::Duration::days(i64::from(days.max(1)));
}

impl Pki {
    /// The PKI in `dir` (nothing is read or written yet).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The CA certificate every side trusts.
    pub fn ca_certificate(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }

    /// Whether the CA exists.
    pub fn exists(&self) -> bool {
        self.ca_certificate().exists()
    }

    /// The server's TLS files.
    pub fn server_files(&self) -> TlsFiles {
        TlsFiles::in_dir(&self.dir, &self.ca_certificate(), "server")
    }

    /// A robot's or viewer's TLS files.
    pub fn files(&self, holder: Holder, name: &Id) -> TlsFiles {
        TlsFiles::in_dir(&self.dir.join(holder.dir()), &self.ca_certificate(), name.as_str())
    }

    /// Makes the site CA (valid `ca_days`) and the server certificate for `sans` (the
    /// names and addresses robots dial, e.g. `site-server.local`, `10.0.0.2`). Refuses a
    /// directory that already has a CA: a new CA would orphan every robot's certificate.
    pub fn init(&self, sans: &[String], ca_days: u32, days: u32) -> Result<(), CertError> {
        if self.exists() {
            return Err(CertError::State(format!(
                "{} already holds a CA; issue certificates from it, or choose another --dir",
                self.dir.display()
            )));
        }
        if sans.is_empty() {
            return Err(CertError::State("give the server at least one --san (a name or address robots dial)".into()));
        }
        let ca_key = KeyPair::generate()?;
        let mut ca = CertificateParams::new(Vec::<String>::new())?;
        ca.distinguished_name.push(DnType::CommonName, "sitetrack site CA");
        ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
        validity(&mut ca, ca_days);
        let ca_cert = ca.self_signed(&ca_key)?;
        write_file(&self.dir.join("ca.key"), &ca_key.serialize_pem(), 0o600)?;
        write_file(&self.ca_certificate(), &ca_cert.pem(), 0o644)?;
        let issuer = Issuer::new(ca, ca_key);
        let mut server = CertificateParams::new(sans.to_vec())?;
        server.distinguished_name.push(DnType::CommonName, "sitetrack site server");
        // Server and client: the server may also dial a site router.
        server.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        server.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        validity(&mut server, days);
        let key = KeyPair::generate()?;
        let cert = server.signed_by(&key, &issuer)?;
        let files = self.server_files();
        write_file(&files.private_key, &key.serialize_pem(), 0o600)?;
        write_file(&files.certificate, &cert.pem(), 0o644)?;
        Ok(())
    }

    /// Issues (or re-issues: rotation) the certificate of robot or viewer `name`, with
    /// common name `name`, valid `days`. A name is either a robot or a viewer, never both.
    pub fn issue(&self, holder: Holder, name: &Id, days: u32) -> Result<TlsFiles, CertError> {
        if !self.exists() {
            return Err(CertError::State(format!("{} holds no CA: run `site-server certs init` first", self.dir.display())));
        }
        let other = match holder {
            Holder::Robot => Holder::Viewer,
            Holder::Viewer => Holder::Robot,
        };
        if self.files(other, name).certificate.exists() {
            return Err(CertError::State(format!("{name} already has a {} certificate; a name is one or the other", other.dir())));
        }
        let ca_key = KeyPair::from_pem(&read(&self.dir.join("ca.key"))?)?;
        let issuer = Issuer::from_ca_cert_pem(&read(&self.ca_certificate())?, ca_key)?;
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params.distinguished_name.push(DnType::CommonName, name.as_str());
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        validity(&mut params, days);
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &issuer)?;
        let files = self.files(holder, name);
        write_file(&files.private_key, &key.serialize_pem(), 0o600)?;
        write_file(&files.certificate, &cert.pem(), 0o644)?;
        Ok(files)
    }
}

/// A certificate file's expiry (`notAfter`), seconds since the UNIX epoch.
pub fn not_after(path: &Path) -> Result<i64, CertError> {
    let text = std::fs::read(path).map_err(io(path))?;
    let parse = || CertError::Parse { path: path.display().to_string() };
    let (_, pem) = x509_parser::pem::parse_x509_pem(&text).map_err(|_| parse())?;
    let cert = pem.parse_x509().map_err(|_| parse())?;
    Ok(cert.validity().not_after.timestamp())
}

/// A certificate file's subject common name.
pub fn common_name(path: &Path) -> Result<String, CertError> {
    let text = std::fs::read(path).map_err(io(path))?;
    let parse = || CertError::Parse { path: path.display().to_string() };
    let (_, pem) = x509_parser::pem::parse_x509_pem(&text).map_err(|_| parse())?;
    let cert = pem.parse_x509().map_err(|_| parse())?;
    let cn = cert.subject().iter_common_name().next().and_then(|a| a.as_str().ok()).ok_or_else(parse)?;
    Ok(cn.to_string())
}

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt as _;

    use super::*;

    #[test]
    fn init_then_issue_gives_named_certificates_and_private_keys() {
        let dir = tempfile::tempdir().unwrap();
        let pki = Pki::new(dir.path().join("pki"));
        pki.init(&["localhost".into(), "127.0.0.1".into()], 3650, 30).unwrap();
        assert!(pki.init(&["localhost".into()], 3650, 30).is_err(), "a second CA is refused");
        let robot = Id::parse("robot-1").unwrap();
        let files = pki.issue(Holder::Robot, &robot, 30).unwrap();
        assert_eq!(common_name(&files.certificate).unwrap(), "robot-1");
        assert_eq!(std::fs::metadata(&files.private_key).unwrap().permissions().mode() & 0o777, 0o600);
        assert_eq!(std::fs::metadata(dir.path().join("pki/ca.key")).unwrap().permissions().mode() & 0o777, 0o600);
        let days = (not_after(&files.certificate).unwrap() - time::OffsetDateTime::now_utc().unix_timestamp()) / 86_400;
        assert!((29..=30).contains(&days), "{days}");
        assert!(pki.issue(Holder::Viewer, &robot, 30).is_err(), "a robot's name is not a viewer's");
        files.check_readable().unwrap();
        pki.server_files().check_readable().unwrap();
        assert!(Pki::new(dir.path().join("none")).issue(Holder::Robot, &robot, 1).is_err());
    }
}
