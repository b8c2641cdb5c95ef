"""A private certificate authority for one lab: the router's and every client's TLS identity.

Made with ``cryptography`` (a maintained library), never by hand. Keys are ECDSA P-256 in
PKCS#8 PEM, which rustls (zenoh's TLS) reads. The router certificate names the hosts and
addresses clients dial (``verify_name_on_connect`` checks them); a client certificate's
common name is its zenoh user name, so the router's ACL can require both the password and
the certificate of the same identity.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from deploy.errors import LabConfigError

__all__ = ["CertAuthority", "Identity", "new_authority"]

#: lifetime of every certificate made here (a lab term, renewed by re-running lab-config)
VALIDITY_DAYS = 400


@dataclass(frozen=True)
class Identity:
    """A PEM certificate and its PEM private key."""

    cert_pem: bytes
    key_pem: bytes

    def write(self, cert_path: Path, key_path: Path) -> None:
        cert_path.write_bytes(self.cert_pem)
        key_path.write_bytes(self.key_pem)
        key_path.chmod(0o600)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "insetnav lab"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _alt_names(hosts: tuple[str, ...]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


class CertAuthority:
    """Signs server and client certificates with one self-signed CA key."""

    def __init__(self, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate,
                 now: dt.datetime) -> None:
        self._key = key
        self.cert = cert
        self._now = now

    @property
    def cert_pem(self) -> bytes:
        return self.cert.public_bytes(serialization.Encoding.PEM)

    def _sign(self, common_name: str, usage: x509.ObjectIdentifier,
              hosts: tuple[str, ...] = ()) -> Identity:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (
            x509.CertificateBuilder()
            .subject_name(_name(common_name))
            .issuer_name(self.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(self._now - dt.timedelta(hours=1))
            .not_valid_after(self._now + dt.timedelta(days=VALIDITY_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
            .add_extension(x509.KeyUsage(
                digital_signature=True, key_encipherment=False, content_commitment=False,
                data_encipherment=False, key_agreement=False, key_cert_sign=False,
                crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        )
        if hosts:
            builder = builder.add_extension(x509.SubjectAlternativeName(_alt_names(hosts)),
                                            critical=False)
        cert = builder.sign(self._key, hashes.SHA256())
        return Identity(cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))

    def server(self, common_name: str, hosts: tuple[str, ...]) -> Identity:
        """The router's identity, valid for every name or address in ``hosts``."""
        if not hosts:
            raise LabConfigError("the router certificate needs at least one host name or IP")
        return self._sign(common_name, ExtendedKeyUsageOID.SERVER_AUTH, hosts)

    def client(self, user: str) -> Identity:
        """A client identity whose common name is the zenoh user name ``user``."""
        return self._sign(user, ExtendedKeyUsageOID.CLIENT_AUTH)


def new_authority(name: str = "insetnav lab CA",
                  now: dt.datetime | None = None) -> CertAuthority:
    """A fresh CA (new key) valid from ``now`` (default: the current UTC time)."""
    now = now or dt.datetime.now(dt.timezone.utc)
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(name))
        .issuer_name(_name(name))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(hours=1))
        .not_valid_after(now + dt.timedelta(days=VALIDITY_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(
            digital_signature=True, key_encipherment=False, content_commitment=False,
            data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
            encipher_only=False, decipher_only=False), critical=True)
        .sign(key, hashes.SHA256())
    )
    return CertAuthority(key, cert, now)
