"""TLS to pmdd's TCP listener (docs/api.md "TLS"): the credentials that pin
the tool's certificate, by its file or by its SHA-256 fingerprint.

pmd.Client(target, tls_cert=...) / (target, tls_fingerprint=...) use these.
"""

import hashlib
import socket
import ssl

import grpc

from pmd.errors import PmdError

# The name pmdd's own (self-signed) certificate carries, whatever address
# the tool has: clients check the certificate for it, not for the target.
DEFAULT_SERVER_NAME = "pmdd"


def normalize_fingerprint(text):
    """'SHA256:AB:CD:..', 'sha256 Fingerprint=AB:..', 'AB:CD:..' or 64 hex
    digits -> 64 lower-case hex digits; ValueError for anything else."""
    t = text.strip().lower()
    for prefix in ("sha256", " fingerprint="):
        if t.startswith(prefix):
            t = t[len(prefix):]
    if t[:1] in (":", " ", "="):
        t = t[1:]
    pairs = t.split(":") if ":" in t else [t[i:i + 2] for i in range(0, len(t), 2)]
    hexdigits = "".join(pairs)
    if len(hexdigits) != 64 or any(len(p) != 2 for p in pairs) or any(c not in "0123456789abcdef" for c in hexdigits):
        raise ValueError(f"{text!r} is not a SHA-256 fingerprint (SHA256:AB:CD:... of 32 bytes, as pmdd logs it)")
    return hexdigits


def pretty_fingerprint(hexdigits):
    return ":".join(hexdigits[i:i + 2] for i in range(0, len(hexdigits), 2)).upper()


def _host_port(target):
    t = target.split("///", 1)[-1] if target.startswith("dns:") else target
    t = t[5:] if t.startswith(("ipv4:", "ipv6:")) else t
    host, _, port = t.rpartition(":")
    if not host or not port.isdigit():
        raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "target", f"TLS needs a HOST:PORT target, got {target!r}")
    return host.strip("[]"), int(port)


def fetch_pinned_certificate(target, fingerprint, timeout=5.0):
    """The server's certificate (PEM) when its SHA-256 is `fingerprint`.

    Python's grpc has no hook to check a certificate itself, so the check is
    done before: one TLS handshake here reads the certificate, its hash is
    compared, and that certificate becomes the channel's only root, so the
    channel's own handshake proves the server holds its key."""
    want = normalize_fingerprint(fingerprint)
    host, port = _host_port(target)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE  # the hash below is the check
    ctx.set_alpn_protocols(["h2"])
    try:
        with socket.create_connection((host, port), timeout=timeout) as raw:
            with ctx.wrap_socket(raw, server_hostname=DEFAULT_SERVER_NAME) as tls:
                der = tls.getpeercert(binary_form=True)
    except (OSError, ssl.SSLError) as e:
        raise PmdError(grpc.StatusCode.UNAVAILABLE, f"cannot reach pmdd's TLS listener at {target}: {e}") from e
    got = hashlib.sha256(der).hexdigest()
    if got != want:
        raise PmdError.local_error(grpc.StatusCode.UNAUTHENTICATED, "tls_fingerprint",
                                   f"the server's certificate is SHA256 {pretty_fingerprint(got)}, not the pinned SHA256 "
                                   f"{pretty_fingerprint(want)}")
    return ssl.DER_cert_to_PEM_cert(der).encode()


def channel_credentials(target, tls_cert=None, tls_fingerprint=None, tls_server_name=DEFAULT_SERVER_NAME):
    """(grpc.ChannelCredentials, channel options) that trust the pinned
    certificate alone; tls_cert is a PEM file (the tool's cert.pem)."""
    if tls_cert is not None and tls_fingerprint is not None:
        raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "tls_fingerprint", "give tls_cert or tls_fingerprint, not both")
    if tls_fingerprint is not None:
        try:
            pem = fetch_pinned_certificate(target, tls_fingerprint)
        except ValueError as e:
            raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "tls_fingerprint", str(e)) from e
    else:
        try:
            with open(tls_cert, "rb") as f:
                pem = f.read()
        except OSError as e:
            raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "tls_cert", f"cannot read {tls_cert}: {e.strerror}") from e
        if b"-----BEGIN CERTIFICATE-----" not in pem:
            raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "tls_cert", f"{tls_cert} holds no PEM certificate")
    options = [("grpc.ssl_target_name_override", tls_server_name)] if tls_server_name else []
    return grpc.ssl_channel_credentials(root_certificates=pem), options
