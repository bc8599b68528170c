"""Who may touch a run: its credentials, Zenoh's access-control rules for it, its TLS files.

Everything here is Zenoh's own security, configured: user/password authentication
(``transport/auth/usrpwd``), access control (``access_control``) and TLS with mutual
authentication (``transport/link/tls``). Nothing of our own travels on the wire.

Two topologies (bus.session_config):

- the star (the default): the orchestrator's session is the only one that listens; every
  participant is a Zenoh client of it, so every message between two participants passes
  the orchestrator's session, and that is where the rules are enforced (``run_acl``). A
  participant never accepts a connection, so it never needs anyone else's password.
- the mesh (``--mesh``, TLS only): every session is a Zenoh peer that listens, and data
  flows on direct links between the participants. Each participant's session enforces
  rules on what reaches it (``mesh_acl``): only its links' producers may put on its inbox,
  only the orchestrator may send it control. Identity is the certificate's common name
  alone: Zenoh's user-password check on a link that a session accepts needs the
  connecting peer's password in its dictionary, so a password scheme would have each
  participant hold its neighbours' passwords.
"""

from __future__ import annotations

import json
import os
import secrets
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.messages.errors import RuntimeFailure

ORCHESTRATOR = "orchestrator"
CREDENTIALS_ENV = "COSIM_CREDENTIALS"
ACCESS_FOLDER = "access"
DICTIONARY = "dictionary.txt"


class AccessError(RuntimeFailure):
    """A credentials file or a TLS folder is missing, unreadable or malformed."""


@dataclass(frozen=True)
class Credentials:
    """What one process needs to join one run: its run, its name, its user and password."""

    run_id: str
    name: str
    user: str
    password: str
    # its Zenoh admin space on (read-only), for the orchestrator's latency probe only
    adminspace: bool = False

    def to_json(self) -> str:
        return json.dumps({"run_id": self.run_id, "name": self.name, "user": self.user,
                           "password": self.password, "adminspace": self.adminspace},
                          indent=1) + "\n"

    @classmethod
    def read(cls, path: Path) -> Credentials:
        try:
            raw = json.loads(Path(path).read_text())
        except OSError as err:
            raise AccessError(f"cannot read the credentials file {path}: "
                              f"{err.strerror or err}") from None
        except ValueError as err:
            raise AccessError(f"the credentials file {path} is not JSON: {err}") from None
        if not isinstance(raw, dict):
            raise AccessError(f"the credentials file {path} does not hold a JSON object")
        fields = {}
        for key in ("run_id", "name", "user", "password"):
            value = raw.get(key)
            if not isinstance(value, str) or not value:
                raise AccessError(f"the credentials file {path} has no {key!r} (a string)")
            fields[key] = value
        return cls(**fields, adminspace=raw.get("adminspace") is True)


def _secret() -> str:
    # 128 bits from the OS generator; URL-safe so it survives any config quoting.
    return secrets.token_urlsafe(16)


class RunAccess:
    """The credentials of one run: a random user and password for each participant and for
    the orchestrator (whose credentials are also what a tool acting for the operator, e.g.
    a query to a participant's service, connects with)."""

    def __init__(self, run_id: str, names: Iterable[str]) -> None:
        self.run_id = run_id
        self.names = list(names)
        suffix = secrets.token_hex(4)
        self.credentials = {
            name: Credentials(run_id, name, f"{name}-{suffix}", _secret())
            for name in [ORCHESTRATOR, *self.names]
        }

    def user(self, name: str) -> str:
        return self.credentials[name].user

    def dictionary_text(self) -> str:
        """Zenoh's user-password dictionary: one ``user:password`` a line."""
        return "".join(f"{c.user}:{c.password}\n" for c in self.credentials.values())

    def write(self, run_folder: Path, adminspace: bool = False) -> Path:
        """The access folder of the run (mode 0700, files 0600): the orchestrator's
        dictionary and one credentials file per process. Returns the folder."""
        folder = Path(run_folder) / ACCESS_FOLDER
        folder.mkdir(mode=0o700, exist_ok=True)
        os.chmod(folder, 0o700)
        _write_private(folder / DICTIONARY, self.dictionary_text())
        for name, cred in self.credentials.items():
            cred = Credentials(cred.run_id, cred.name, cred.user, cred.password,
                               adminspace and name != ORCHESTRATOR)
            _write_private(self.path(run_folder, name), cred.to_json())
        return folder

    @staticmethod
    def path(run_folder: Path, name: str) -> Path:
        return Path(run_folder) / ACCESS_FOLDER / f"{name}.json"


def _write_private(path: Path, text: str) -> None:
    # Created 0600 from the start: never readable by others, not even for a moment.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, stat.S_IRUSR | stat.S_IWUSR)
    with os.fdopen(fd, "w") as out:
        out.write(text)
    os.chmod(path, 0o600)


def remove_access(run_folder: Path) -> None:
    """Delete the run's credentials once the run is over (they are worthless then)."""
    folder = Path(run_folder) / ACCESS_FOLDER
    if not folder.is_dir():
        return
    for item in folder.iterdir():
        try:
            item.unlink()
        except OSError:
            pass
    try:
        folder.rmdir()
    except OSError:
        pass


# -- access control --------------------------------------------------------------------
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def _rule(rule_id: str, messages: list[str], keys: list[str], flow: str) -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow",
            "key_exprs": sorted(set(keys))}


def run_acl(run_id: str, users: dict[str, str], produces: dict[str, list[str]],
            cert_names: dict[str, str] | None = None, adminspace: bool = False,
            lobby: dict[str, str] | None = None, mesh: bool = False) -> dict[str, Any]:
    """The ``access_control`` section of the orchestrator's session for one run.

    Default deny. ``users`` maps each participant (and the orchestrator) to its Zenoh
    user; ``produces`` maps each participant to the data keys it publishes. Ingress (what
    a participant sends the orchestrator's session, which routes it) is what is allowed
    explicitly, per participant:

    - put: its own data keys (``<base>/to/<consumer>/data/<itself>/<port>``), its own
      progress key (``<base>/ctl/up/<itself>``) and its own start-up warm-up key
      (``<base>/warmup/<itself>``, which the orchestrator takes in and drops); no other key,
      so nobody else's outputs, no grants, no aborts to anyone.
    - declare_subscriber: its own inbox only (``<base>/to/<itself>/**``).
    - declare_queryable and reply: its own status and services.
    - query: the orchestrator's delivery question and its own lobby slot (its process's:
      ``lobby`` maps a participant of a [placement] group to the group, whose process joins
      for all of them).
    - liveliness: its own token, a subscriber to the orchestrator's.

    The orchestrator's credentials (a tool acting for the operator) may query status and
    the participants' services, nothing else. Egress (what the orchestrator's session
    forwards to a participant) is allowed on the run's keys: a participant only receives
    what its allowed subscriptions and queries ask for. No remote session may query the
    admin space (``@/...``) through the orchestrator; with ``adminspace`` (the latency
    probe is on) the orchestrator's own session may query the participants'.

    With ``mesh`` the subjects are certificates only (``cert_names`` is then required and
    ``users`` unused): nobody has a password in a mesh (see the module's docstring).
    """
    if mesh and not cert_names:
        raise ValueError("a mesh's access rules match certificates: give cert_names")
    base = f"cosim/{run_id}"
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    cert_names = dict(cert_names or {})
    if mesh:
        # a tool acting for the operator holds the orchestrator's certificate
        cert_names.setdefault(ORCHESTRATOR, ORCHESTRATOR)

    made: dict[tuple[str, str], str] = {}

    def subject(name: str) -> str:
        # One subject per process: the participants of a [placement] group share their
        # process's user (and certificate), and its policies are the union of theirs.
        who = ("" if mesh else users[name], cert_names.get(name, ""))
        if who in made:
            return made[who]
        entry: dict[str, Any] = {"id": f"s-{name}"}
        if not mesh:
            entry["usernames"] = [users[name]]
        if name in cert_names:
            # With TLS both must match, the certificate and the password (in a mesh the
            # certificate alone).
            entry["cert_common_names"] = [cert_names[name]]
        if len(entry) == 1:
            raise ValueError(f"{name!r} has neither a user nor a certificate name: a subject "
                             "of nothing would match every session")
        subjects.append(entry)
        made[who] = entry["id"]
        return entry["id"]

    for name in produces:
        own = [
            _rule(f"{name}-put", ["put"], [*produces[name], f"{base}/ctl/up/{name}",
                                             f"{base}/warmup/{name}"], "ingress"),
            _rule(f"{name}-sub", ["declare_subscriber"], [f"{base}/to/{name}/**"], "ingress"),
            _rule(f"{name}-serve", ["declare_queryable", "reply"],
                  [f"{base}/status/{name}", f"{base}/svc/{name}/**"], "ingress"),
            _rule(f"{name}-ask", ["query"],
                  [f"{base}/svc/{ORCHESTRATOR}/delivered",
                   f"cosim/lobby/{run_id}/{(lobby or {}).get(name, name)}"],
                  "ingress"),
            _rule(f"{name}-token", ["liveliness_token"], [f"{base}/alive/{name}"], "ingress"),
            _rule(f"{name}-watch", ["declare_liveliness_subscriber", "liveliness_query"],
                  [f"{base}/alive/{ORCHESTRATOR}"], "ingress"),
            _rule(f"{name}-receive", _ALL_MESSAGES, [f"{base}/**", f"cosim/lobby/{run_id}/**"],
                  "egress"),
        ]
        if adminspace:
            # The orchestrator's latency probe (netprobe.py) asks the participant's admin
            # space; nobody else's query on @/ passes ingress, so only the probe reaches it.
            own += [_rule(f"{name}-admin", ["declare_queryable", "reply"], ["@/**"], "ingress"),
                    _rule(f"{name}-probed", ["query"], ["@/**"], "egress")]
        rules.extend(own)
        policies.append({"id": f"p-{name}", "rules": [r["id"] for r in own],
                         "subjects": [subject(name)]})
    operator = [
        _rule("operator-ask", ["query"], [f"{base}/status/*", f"{base}/svc/**"], "ingress"),
        _rule("operator-receive", ["reply", "declare_queryable"],
              [f"{base}/status/*", f"{base}/svc/**"], "egress"),
    ]
    rules.extend(operator)
    policies.append({"id": "p-operator", "rules": [r["id"] for r in operator],
                     "subjects": [subject(ORCHESTRATOR)]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def mesh_acl(run_id: str, inbound: dict[str, list[str]], consumers: dict[str, str],
             adminspace: bool = False) -> dict[str, Any]:
    """The ``access_control`` section of one participant process's session in a mesh.

    Default deny; subjects are certificate common names: the orchestrator's
    (``orchestrator``) and each neighbour process's (its name). ``inbound`` maps each
    process that produces for this one to the data keys it may put here (``<base>/to/
    <lead>/data/<its participant>/<port>``, one per link); ``consumers`` maps each process
    this one produces for to its lead, whose inbox subscription (``<base>/to/<lead>/**``)
    is the only declaration taken from it. Ingress from a neighbour is nothing else: not
    another's outputs, not control, not a query. The orchestrator may send everything on
    the run's keys (its grants, aborts, declarations, status and service queries; with
    ``adminspace``, its latency probe's queries on ``@/``). Egress goes to these subjects
    only, so a stranger's certificate signed by the same CA gets nothing from here either.
    """
    base = f"cosim/{run_id}"
    run_keys = [f"{base}/**", f"cosim/lobby/{run_id}/**"]
    orchestrator_keys = [*run_keys, "@/**"] if adminspace else run_keys
    rules = [_rule("orchestrator-send", _ALL_MESSAGES, orchestrator_keys, "ingress"),
             _rule("orchestrator-receive", _ALL_MESSAGES, orchestrator_keys, "egress")]
    subjects = [{"id": "s-orchestrator", "cert_common_names": [ORCHESTRATOR]}]
    policies = [{"id": "p-orchestrator", "rules": ["orchestrator-send",
                                                   "orchestrator-receive"],
                 "subjects": ["s-orchestrator"]}]
    for neighbour in sorted(set(inbound) | set(consumers)):
        if neighbour == ORCHESTRATOR:
            raise ValueError("no participant process may be called 'orchestrator'")
        own = [_rule(f"{neighbour}-receive", _ALL_MESSAGES, run_keys, "egress")]
        if neighbour in inbound:
            own.append(_rule(f"{neighbour}-put", ["put"], inbound[neighbour], "ingress"))
        if neighbour in consumers:
            own.append(_rule(f"{neighbour}-sub", ["declare_subscriber"],
                             [f"{base}/to/{consumers[neighbour]}/**"], "ingress"))
        rules.extend(own)
        subjects.append({"id": f"s-{neighbour}", "cert_common_names": [neighbour]})
        policies.append({"id": f"p-{neighbour}", "rules": [r["id"] for r in own],
                         "subjects": [f"s-{neighbour}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


# -- TLS ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TlsFiles:
    """A process's side of mutual TLS: the CA that signs everyone, its certificate, its key.

    The folder layout is the one docker/make-test-ca.sh writes: ``ca.pem``, and for each
    NAME (the orchestrator and each participant) ``NAME/cert.pem`` and ``NAME/key.pem``;
    a participant's certificate has its name as common name.
    """

    ca: Path
    cert: Path
    key: Path

    @classmethod
    def from_folder(cls, folder: Path, name: str) -> TlsFiles:
        folder = Path(folder)
        files = cls(folder / "ca.pem", folder / name / "cert.pem", folder / name / "key.pem")
        for path in (files.ca, files.cert, files.key):
            if not path.is_file():
                raise AccessError(f"TLS folder {folder}: {path} is missing (make one with "
                                  f"docker/make-test-ca.sh {folder} {name} ...)")
        return files
