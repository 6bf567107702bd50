"""Roles and pmdd's tokens file (protocol/SPEC.md "Authorization").

pmdd writes `<state-dir>/tokens` (mode 0600) on its first start, one line
per role: `ROLE TOKEN`, roles `viewer operator engineer admin`. A client
sends `authorization: Bearer TOKEN`; a token may call every method whose
least role (the `(pmd.v1.min_role)` option in the .proto files) is at or
below its own.
"""

import grpc

from pmd.errors import PmdError

# Lowest first: the order of pmd.v1.Role (ROLE_VIEWER = 2 ... ROLE_ADMIN = 5).
ROLES = ("viewer", "operator", "engineer", "admin")


def role_name(role):
    """"viewer", ..., from a name in any case, "ROLE_VIEWER", or a pmd.v1.Role number."""
    if isinstance(role, int) and not isinstance(role, bool):
        index = role - 2  # ROLE_VIEWER = 2
        if 0 <= index < len(ROLES):
            return ROLES[index]
        raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "role",
                                   f"pmd.v1.Role {role} has no token (viewer 2 .. admin 5)")
    name = str(role).strip().lower()
    if name.startswith("role_"):
        name = name[5:]
    if name not in ROLES:
        raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "role",
                                   f"must be one of {', '.join(ROLES)}, got {role!r}")
    return name


def parse_tokens(text, source="tokens"):
    """{role: token} from a tokens file's text.

    Blank lines and lines starting with "#" are skipped; a line of a role
    this SDK does not know (a newer daemon's) is skipped too. Anything else
    that is not `ROLE TOKEN` is refused, naming the line."""
    tokens = {}
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 2:
            raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, f"{source}:{number}",
                                       "must be 'ROLE TOKEN'")
        role, token = parts[0].lower(), parts[1]
        if role in ROLES:
            tokens[role] = token
    if not tokens:
        raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, source,
                                   f"no token of any role ({', '.join(ROLES)})")
    return tokens


def choose_token(tokens, role=None):
    """(role, token) from parse_tokens()'s dict: the role asked for, or the
    highest the file has."""
    if role is not None:
        name = role_name(role)
        if name not in tokens:
            raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "role",
                                       f"the tokens file has no {name} token")
        return name, tokens[name]
    for name in reversed(ROLES):
        if name in tokens:
            return name, tokens[name]
    raise PmdError.local_error(grpc.StatusCode.INVALID_ARGUMENT, "role", "no token")  # parse_tokens refuses this


def read_token_file(path, role=None):
    """(role, token) from a tokens file: the role asked for, else the highest."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise PmdError.local_error(grpc.StatusCode.UNAUTHENTICATED, "token_file",
                                   f"cannot read {path}: {e.strerror or e}") from e
    return choose_token(parse_tokens(text, str(path)), role)
