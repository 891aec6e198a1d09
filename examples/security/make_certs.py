"""Make a CA, the certificates of a robot's node, executive and people, and the zenoh
configurations of examples/security/ with their paths filled in.

    python examples/security/make_certs.py OUT_DIR [--operator NAME]... [--viewer NAME]...
        [--host ADDRESS]... [--days N]

writes into OUT_DIR:

- ``ca.pem`` (give it to every machine) and ``ca-key.pem`` (keep it off the robot: with it
  anyone can mint certificates the robot trusts);
- ``macgyver-node.pem`` / ``-key.pem``: the device node's certificate (a server name for
  each ``--host``, default 127.0.0.1 and localhost, which clients check);
- ``macgyver-executive.pem`` / ``-key.pem``: the executive's (client of the node, server
  of the monitors, so it names the hosts too);
- ``macgyver-router.pem`` / ``-key.pem``: a zenoh router's, for ``router.json5``;
- ``operator-NAME.pem`` / ``viewer-NAME.pem`` and their keys, one per ``--operator`` /
  ``--viewer`` (default: operator alice, viewer bob): the common name is the identity the
  executive records for a control;
- ``node.json5``, ``executive.json5``, ``executive-monitoring.json5``, ``router.json5``
  and one
  ``<common name>.json5`` per person, rendered from the templates beside this script
  (``${CERTS}``, ``${NAME}``, ``${OPERATORS}``, ``${VIEWERS}`` replaced, and one
  access-control rule per operator for its own control key in place of ``${STEER_...}``).

Needs the ``cryptography`` package (the project's ``dev`` extra; ``pip install
cryptography`` elsewhere). docs/security.md says how the pieces are deployed.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

TEMPLATES = Path(__file__).resolve().parent
NODE = "macgyver-node"
EXECUTIVE = "macgyver-executive"
ROUTER = "macgyver-router"
# Templates rendered once each; console.json5 is rendered once per person.
SHARED_TEMPLATES = ("node.json5", "executive.json5", "executive-monitoring.json5", "router.json5")


@dataclass(frozen=True)
class Issued:
    """What :func:`generate` wrote: the folder, and each person's common name."""

    folder: Path
    operators: tuple[str, ...]
    viewers: tuple[str, ...]

    def config(self, name: str) -> Path:
        """A rendered configuration: "node", "executive", "executive-monitoring" or a
        person's common name ("operator-alice")."""
        return self.folder / f"{name}.json5"


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(key: ec.EllipticCurvePrivateKey, path: Path) -> None:
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    path.write_bytes(pem)
    os.chmod(path, 0o600)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def _validity(builder: x509.CertificateBuilder, days: int) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.timezone.utc)
    return builder.not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(
        now + datetime.timedelta(days=days)
    )


def _make_ca(folder: Path, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = _key()
    name = _name("macgyver example CA")
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    certificate = _validity(builder, days).sign(key, hashes.SHA256())
    (folder / "ca.pem").write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    _write_key(key, folder / "ca-key.pem")
    return certificate, key


def _issue(
    folder: Path,
    common_name: str,
    ca: tuple[x509.Certificate, ec.EllipticCurvePrivateKey],
    *,
    hosts: Sequence[str],
    days: int,
) -> None:
    ca_certificate, ca_key = ca
    key = _key()
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(ca_certificate.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
            critical=False,
        )
    )
    if hosts:  # a server too: the names clients check (verify_name_on_connect)
        builder = builder.add_extension(_san(hosts), critical=False)
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
    builder = builder.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    certificate = _validity(builder, days).sign(ca_key, hashes.SHA256())
    (folder / f"{common_name}.pem").write_bytes(
        certificate.public_bytes(serialization.Encoding.PEM)
    )
    _write_key(key, folder / f"{common_name}-key.pem")


def _names(names: Sequence[str]) -> str:
    """``"${OPERATORS}"`` becomes ``"operator-alice", "operator-carol"``."""
    return ", ".join(json.dumps(name) for name in names)


def _steering(operators: Sequence[str]) -> dict[str, str]:
    """Per operator: a rule letting it query only its own control key, its subject, and
    the policy joining the two (the "${STEER_...}" placeholders)."""
    rules, subjects, policies = [], [], []
    for name in operators:
        rule = f"steer as {name}"
        rules.append(
            {
                "id": rule,
                "permission": "allow",
                "flows": ["ingress", "egress"],
                "messages": ["query", "reply"],
                "key_exprs": [f"macgyver/*/executive/control/{name}"],
            }
        )
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"rules": [rule], "subjects": [name]})
    return {
        '"${STEER_RULES}"': ", ".join(json.dumps(rule) for rule in rules),
        '"${STEER_SUBJECTS}"': ", ".join(json.dumps(subject) for subject in subjects),
        '"${STEER_POLICIES}"': ", ".join(json.dumps(policy) for policy in policies),
    }


def render(
    template: str, *, folder: Path, name: str, operators: Sequence[str], viewers: Sequence[str]
) -> str:
    """A template's text with its placeholders filled in."""
    text = template.replace('"${OPERATORS}"', _names(operators))
    text = text.replace('"${VIEWERS}"', _names(viewers))
    for placeholder, value in _steering(operators).items():
        text = text.replace(placeholder, value)
    text = text.replace("${CERTS}", json.dumps(str(folder))[1:-1])
    return text.replace("${NAME}", name)


def generate(
    folder: Path,
    *,
    operators: Sequence[str] = ("alice",),
    viewers: Sequence[str] = ("bob",),
    hosts: Sequence[str] = ("127.0.0.1", "localhost"),
    days: int = 365,
) -> Issued:
    """Write the CA, every certificate and every configuration into ``folder``."""
    folder = folder.resolve()
    folder.mkdir(parents=True, exist_ok=True)
    ca = _make_ca(folder, days)
    operator_names = tuple(f"operator-{name}" for name in operators)
    viewer_names = tuple(f"viewer-{name}" for name in viewers)
    if not operator_names or not viewer_names:
        raise ValueError("give at least one operator and one viewer")
    for common_name in (NODE, EXECUTIVE, ROUTER):
        _issue(folder, common_name, ca, hosts=hosts, days=days)
    for common_name in (*operator_names, *viewer_names):
        _issue(folder, common_name, ca, hosts=(), days=days)
    fill = {"folder": folder, "operators": operator_names, "viewers": viewer_names}
    for template in SHARED_TEMPLATES:
        text = (TEMPLATES / template).read_text()
        (folder / template).write_text(render(text, name="", **fill))
    console = (TEMPLATES / "console.json5").read_text()
    for common_name in (*operator_names, *viewer_names):
        (folder / f"{common_name}.json5").write_text(render(console, name=common_name, **fill))
    return Issued(folder=folder, operators=operator_names, viewers=viewer_names)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder to write (created if missing)")
    parser.add_argument("--operator", action="append", help="an operator's name (repeatable)")
    parser.add_argument("--viewer", action="append", help="a viewer's name (repeatable)")
    parser.add_argument(
        "--host", action="append", help="an address or name the servers are reached by"
    )
    parser.add_argument("--days", type=int, default=365, help="validity (default 365 days)")
    args = parser.parse_args(argv)
    issued = generate(
        args.out,
        operators=args.operator or ("alice",),
        viewers=args.viewer or ("bob",),
        hosts=args.host or ("127.0.0.1", "localhost"),
        days=args.days,
    )
    print(f"wrote the CA, certificates and configurations to {issued.folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
