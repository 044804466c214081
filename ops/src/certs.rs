//! A private CA and certificates signed by it, for `acrnav certs` and tests: what `--tls-ca`,
//! `--tls-cert`/`--tls-key`, `--tls-client-ca` and `--tls-client-cert`/`--tls-client-key` (or a
//! Kubernetes Secret per component) take.
//!
//! [`generate_set`] issues one certificate per component, so that no pod holds another's key:
//! a component with host names gets a certificate valid for them as a server and usable as a
//! client (mutual TLS), one without host names a client-only certificate (an operator's, for
//! `acrnav status`). [`generate`] is the one-server shorthand.

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

use crate::OpsError;

/// PEM texts of a CA certificate and of a server certificate and key signed by it.
#[derive(Debug, Clone)]
pub struct Certs {
    /// The CA certificate (`ca.crt`, `--tls-ca`).
    pub ca_pem: String,
    /// The server certificate (`tls.crt`, `--tls-cert`).
    pub cert_pem: String,
    /// The server's private key (`tls.key`, `--tls-key`).
    pub key_pem: String,
}

/// What one component's certificate is for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeafSpec {
    /// The component (the certificate's common name; a file or Secret name part).
    pub name: String,
    /// DNS names or IP addresses it serves under; empty for a client-only certificate.
    pub hosts: Vec<String>,
}

impl std::str::FromStr for LeafSpec {
    type Err = OpsError;

    /// `NAME=HOST,HOST,...`, or `NAME` alone for a client-only certificate.
    fn from_str(s: &str) -> Result<Self, OpsError> {
        let (name, hosts) = s.split_once('=').unwrap_or((s, ""));
        let valid_name = !name.is_empty()
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
        if !valid_name {
            return Err(OpsError::Invalid(format!(
                "component {s:?}: the name before `=` must be letters, digits, `-` or `_` (it names a folder)"
            )));
        }
        let hosts: Vec<String> = hosts
            .split(',')
            .map(str::trim)
            .filter(|h| !h.is_empty())
            .map(str::to_owned)
            .collect();
        Ok(Self {
            name: name.to_owned(),
            hosts,
        })
    }
}

/// One issued certificate.
#[derive(Debug, Clone)]
pub struct Leaf {
    /// [`LeafSpec::name`].
    pub name: String,
    /// The certificate (`tls.crt`).
    pub cert_pem: String,
    /// Its private key (`tls.key`).
    pub key_pem: String,
}

/// A CA and the certificates it signed, in the order asked for.
#[derive(Debug, Clone)]
pub struct CertSet {
    /// The CA certificate (`ca.crt`).
    pub ca_pem: String,
    /// One per [`LeafSpec`].
    pub leaves: Vec<Leaf>,
}

fn tls_err(what: &str, e: &rcgen::Error) -> OpsError {
    OpsError::Tls {
        what: what.to_owned(),
        reason: e.to_string(),
    }
}

/// A new CA and a certificate per spec, signed by it. Names must be distinct.
pub fn generate_set(specs: &[LeafSpec]) -> Result<CertSet, OpsError> {
    if specs.is_empty() {
        return Err(OpsError::Invalid(
            "no component to issue a certificate for".into(),
        ));
    }
    for (i, s) in specs.iter().enumerate() {
        if specs[..i].iter().any(|o| o.name == s.name) {
            return Err(OpsError::Invalid(format!(
                "component {:?} named twice",
                s.name
            )));
        }
    }
    let ca_key = KeyPair::generate().map_err(|e| tls_err("generating the CA key", &e))?;
    let mut ca =
        CertificateParams::new(Vec::<String>::new()).map_err(|e| tls_err("CA parameters", &e))?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(DnType::CommonName, "acrnav private CA");
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let ca_cert = ca
        .self_signed(&ca_key)
        .map_err(|e| tls_err("signing the CA", &e))?;
    let issuer = Issuer::new(ca, ca_key);
    let mut leaves = Vec::with_capacity(specs.len());
    for spec in specs {
        let what = |step: &str| format!("{step} of component {}", spec.name);
        let key = KeyPair::generate().map_err(|e| tls_err(&what("the key"), &e))?;
        let mut params = CertificateParams::new(spec.hosts.clone())
            .map_err(|e| tls_err(&what("the host names"), &e))?;
        params
            .distinguished_name
            .push(DnType::CommonName, spec.name.clone());
        params.extended_key_usages = if spec.hosts.is_empty() {
            vec![ExtendedKeyUsagePurpose::ClientAuth]
        } else {
            vec![
                ExtendedKeyUsagePurpose::ServerAuth,
                ExtendedKeyUsagePurpose::ClientAuth,
            ]
        };
        let cert = params
            .signed_by(&key, &issuer)
            .map_err(|e| tls_err(&what("signing the certificate"), &e))?;
        leaves.push(Leaf {
            name: spec.name.clone(),
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
        });
    }
    Ok(CertSet {
        ca_pem: ca_cert.pem(),
        leaves,
    })
}

/// A new CA and a server certificate valid for `hosts` (DNS names or IP addresses), also usable
/// as a client certificate.
pub fn generate(hosts: &[String]) -> Result<Certs, OpsError> {
    if hosts.is_empty() {
        return Err(OpsError::Invalid(
            "a server certificate needs at least one host name or address".into(),
        ));
    }
    let mut set = generate_set(&[LeafSpec {
        name: hosts[0].clone(),
        hosts: hosts.to_vec(),
    }])?;
    let leaf = set.leaves.remove(0);
    Ok(Certs {
        ca_pem: set.ca_pem,
        cert_pem: leaf.cert_pem,
        key_pem: leaf.key_pem,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaf_specs_parse_and_bad_names_are_refused() {
        let s: LeafSpec = "replay=a.b, 127.0.0.1".parse().unwrap();
        assert_eq!(s.name, "replay");
        assert_eq!(s.hosts, ["a.b", "127.0.0.1"]);
        let op: LeafSpec = "operator".parse().unwrap();
        assert!(op.hosts.is_empty());
        for bad in ["", "=x", "../x=y", "a b=c"] {
            let e = bad.parse::<LeafSpec>().unwrap_err().to_string();
            assert!(e.contains("name"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_set_has_one_certificate_per_component_and_refuses_duplicates() {
        let specs: Vec<LeafSpec> = ["a=localhost", "b=127.0.0.1", "op"]
            .iter()
            .map(|s| s.parse().unwrap())
            .collect();
        let set = generate_set(&specs).unwrap();
        assert_eq!(set.leaves.len(), 3);
        let keys: std::collections::HashSet<_> = set.leaves.iter().map(|l| &l.key_pem).collect();
        assert_eq!(keys.len(), 3, "every component has its own key");
        let dup = [specs[0].clone(), specs[0].clone()];
        assert!(
            generate_set(&dup)
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
        assert!(generate_set(&[]).is_err());
    }
}
