//! A private CA and a server certificate signed by it, for `acrnav certs` and tests: what
//! `--tls-ca`, `--tls-cert` and `--tls-key` (or a Kubernetes TLS Secret) take.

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

/// A new CA and a server certificate valid for `hosts` (DNS names or IP addresses).
pub fn generate(hosts: &[String]) -> Result<Certs, OpsError> {
    let err = |what: &str, e: rcgen::Error| OpsError::Tls {
        what: what.to_owned(),
        reason: e.to_string(),
    };
    if hosts.is_empty() {
        return Err(OpsError::Invalid(
            "a server certificate needs at least one host name or address".into(),
        ));
    }
    let ca_key = KeyPair::generate().map_err(|e| err("generating the CA key", e))?;
    let mut ca =
        CertificateParams::new(Vec::<String>::new()).map_err(|e| err("CA parameters", e))?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(DnType::CommonName, "acrnav private CA");
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let ca_cert = ca
        .self_signed(&ca_key)
        .map_err(|e| err("signing the CA", e))?;
    let key = KeyPair::generate().map_err(|e| err("generating the server key", e))?;
    let mut server =
        CertificateParams::new(hosts.to_vec()).map_err(|e| err("server certificate hosts", e))?;
    server
        .distinguished_name
        .push(DnType::CommonName, hosts[0].clone());
    server.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    let issuer = Issuer::new(ca, ca_key);
    let cert = server
        .signed_by(&key, &issuer)
        .map_err(|e| err("signing the server certificate", e))?;
    Ok(Certs {
        ca_pem: ca_cert.pem(),
        cert_pem: cert.pem(),
        key_pem: key.serialize_pem(),
    })
}
