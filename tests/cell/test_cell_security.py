"""Security of ``aimmcal cell serve``: loopback by default; otherwise Basic256Sha256 SignAndEncrypt with
trusted client certificates only (anonymous and untrusted clients refused). Certificates are made here
with ``cryptography`` (an asyncua dependency)."""

from __future__ import annotations

import datetime as dt
import ipaddress

import pytest
from tests.cell._servers import Served, free_port

from aimmcal.cell.client import CellError, ClientSecurity, connect
from aimmcal.cli import main
from aimmcal.workflow.workshop import load_workshop


def _certificate(folder, name: str, uri: str) -> tuple:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=1))
        .not_valid_after(now + dt.timedelta(days=30))
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.UniformResourceIdentifier(uri), x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=True,
                key_encipherment=True,
                data_encipherment=True,
                key_agreement=False,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        .sign(key, hashes.SHA256())
    )
    c, k = folder / f"{name}.der", folder / f"{name}.pem"
    c.write_bytes(cert.public_bytes(serialization.Encoding.DER))
    k.write_bytes(
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.TraditionalOpenSSL, serialization.NoEncryption())
    )
    return c, k


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    server = _certificate(d, "cell", "urn:aimmcal:cell")
    trusted = _certificate(d, "trusted", "urn:aimmcal:client")
    untrusted = _certificate(d, "untrusted", "urn:aimmcal:client")
    srv = Served(
        "--seed", "0", "--secure", "--certificate", str(server[0]), "--private-key", str(server[1]), "--trust", str(trusted[0])
    )
    try:
        yield srv.ready(), server, trusted, untrusted
    finally:
        srv.stop()


def test_an_address_off_the_loopback_needs_certificates(tmp_path, capsys):
    url = f"opc.tcp://0.0.0.0:{free_port()}"
    assert main(["cell", "serve", "--endpoint", url]) == 2
    err = capsys.readouterr().err
    assert f"{url}: an endpoint off the loopback needs --certificate, --private-key and at least one --trust" in err
    cert = tmp_path / "c.der"
    cert.write_bytes(b"x")
    assert main(["cell", "serve", "--endpoint", url, "--certificate", str(cert), "--private-key", str(cert)]) == 2
    assert "at least one --trust" in capsys.readouterr().err


def test_a_client_without_security_is_refused(secure):
    srv, *_ = secure
    with pytest.raises(CellError, match=rf"{srv.url}: the cell refused the session .*No matching endpoints"):
        connect(srv.url, load_workshop(None), timeout_s=10)


def test_an_anonymous_session_on_the_encrypted_channel_is_refused(secure):
    """The channel encrypted with a trusted certificate, but no identity: the session is refused."""
    import asyncio

    from asyncua import Client, ua
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

    srv, server, trusted, _ = secure

    async def anonymous():
        c = Client(srv.url, timeout=10)
        c.application_uri = "urn:aimmcal:client"
        await c.set_security(
            SecurityPolicyBasic256Sha256,
            str(trusted[0]),
            str(trusted[1]),
            server_certificate=str(server[0]),
            mode=ua.MessageSecurityMode.SignAndEncrypt,
        )
        try:
            await c.connect()
        finally:
            await c.disconnect()

    with pytest.raises(ua.UaError, match="Anonymous|identity|IdentityToken|BadUserAccessDenied"):
        asyncio.run(anonymous())


def test_an_untrusted_certificate_is_refused(secure):
    srv, server, _, untrusted = secure
    sec = ClientSecurity(untrusted[0], untrusted[1], server[0])
    with pytest.raises(CellError, match=rf"{srv.url}: the cell refused the session \(BadUserAccessDenied"):
        connect(srv.url, load_workshop(None), timeout_s=10, security=sec)


def test_a_trusted_certificate_is_served(secure):
    srv, server, trusted, _ = secure
    ws = load_workshop(None)
    with connect(srv.url, ws, timeout_s=10, security=ClientSecurity(trusted[0], trusted[1], server[0])) as conn:
        conn.devices().drive_to(ws.workstations[0].name)
        assert conn.seq == 1 and conn.simulation_seed == 0
