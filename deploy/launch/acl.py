"""`scenaug secure-router`: a router config with one account and one ACL rule per actor.

The shipped ``deploy/launch/zenoh/secure-router.json5`` lets every actor share the
``actor`` account, so any client holding it may publish on every actor's key.
This command writes the recommended set-up instead: each actor id is its own
user, allowed to publish only ``transitions/<id>``, ``stats/actor/<id>`` and its
own liveliness token, and only the learner receives transitions (the run's
data; without the batch key an incarnation receives at its join, a reader could
not forge one anyway: :mod:`scenaug.learner.fleet.admission`). Each
``--viewers`` user (default: one, ``viewer``) may subscribe to the run's stats
and do nothing else: no publishing, no queries, no other key::

    scenaug secure-router --actors b-0,b-1 --out secrets/router.json5 --credentials secrets/credentials.txt
    scenaug learner --zenoh-config secrets/router.json5 --listen tls/0.0.0.0:7447 ...

Passwords are generated for users missing from the credentials file (existing
ones are kept) and the file is written with mode 600.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shlex
from pathlib import Path
from typing import Any

from scenaug.common.errors import ConfigError
from scenaug.common.wire.topics import validate_id
from scenaug.common.wire.vocabulary import Role

RECEIVE = ["put", "delete", "query", "reply", "declare_subscriber", "declare_queryable",
           "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]  # fmt: skip
CONFIG_KEYS = ["scenaug/*/config", "scenaug/*/config/join/*/*"]
"""The served config and the join requests: everyone asks, only the learner answers."""
LISTEN = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
SHARED_KEYS = ["scenaug/*/policy", "scenaug/*/policy/latest", "scenaug/*/control", "scenaug/*/stats/**",
               "scenaug/*/eval", "scenaug/*/alive/**", *CONFIG_KEYS]  # fmt: skip
"""What every authenticated client may receive: everything but the transitions."""
VIEWER_KEYS = ["scenaug/*/stats/**"]
"""All a viewer may subscribe to and receive: the metrics every process publishes."""
RESERVED = (Role.LEARNER, Role.EVALUATOR)


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def _own_keys(role: str, sender_id: str) -> list[str]:
    return [f"scenaug/*/stats/{role}/{sender_id}", f"scenaug/*/alive/{role}/{sender_id}/*"]


def _check_accounts(actor_ids: list[str], viewers: list[str]) -> None:
    for actor in actor_ids:
        validate_id(actor, "actor id")
        if actor in RESERVED:
            raise ConfigError(f"actor id {actor!r}: that name is the {actor}'s account")
    for viewer in viewers:
        validate_id(viewer, "viewer")
        if viewer in RESERVED or viewer in actor_ids:
            owner = f"the {viewer}'s" if viewer in RESERVED else "an actor's"
            raise ConfigError(f"viewer {viewer!r}: that name is {owner} account (name the viewers with --viewers)")


def access_control(actor_ids: list[str], viewers: list[str] | None = None) -> dict[str, Any]:
    """Deny by default; each role and each actor may publish only its own keys, and
    each viewer (default ``["viewer"]``) may only subscribe to and receive the stats."""
    viewers = ["viewer"] if viewers is None else viewers
    _check_accounts(actor_ids, viewers)
    rules = [
        _rule("everyone-receive", "egress", RECEIVE, SHARED_KEYS),
        _rule("everyone-listen", "ingress", LISTEN, ["scenaug/**"]),
        _rule("learner-receive-transitions", "egress", RECEIVE, ["scenaug/*/transitions/*"]),
        _rule("learner-publish", "ingress", ["put", "declare_queryable", "reply", "liveliness_token"],
              ["scenaug/*/policy", "scenaug/*/policy/latest", "scenaug/*/control", *CONFIG_KEYS,
               *_own_keys(Role.LEARNER, Role.LEARNER)]),
        _rule("evaluator-publish", "ingress", ["put", "liveliness_token"],
              ["scenaug/*/eval", *_own_keys(Role.EVALUATOR, Role.EVALUATOR)]),
    ]  # fmt: skip
    subjects = [{"id": "learners", "usernames": [Role.LEARNER]}, {"id": "evaluators", "usernames": [Role.EVALUATOR]}]
    everyone = ["learners", "evaluators"]
    policies = [
        {"rules": ["learner-receive-transitions", "learner-publish"], "subjects": ["learners"]},
        {"rules": ["evaluator-publish"], "subjects": ["evaluators"]},
    ]
    for actor in actor_ids:
        rules.append(_rule(f"actor-{actor}-publish", "ingress", ["put", "liveliness_token"],
                           [f"scenaug/*/transitions/{actor}", *_own_keys(Role.ACTOR, actor)]))  # fmt: skip
        subjects.append({"id": f"actor-{actor}", "usernames": [actor]})
        policies.append({"rules": [f"actor-{actor}-publish"], "subjects": [f"actor-{actor}"]})
        everyone.append(f"actor-{actor}")
    policies.insert(0, {"rules": ["everyone-receive", "everyone-listen"], "subjects": everyone})
    if viewers:
        rules += [_rule("viewer-listen", "ingress", ["declare_subscriber"], VIEWER_KEYS),
                  _rule("viewer-receive", "egress", ["put"], VIEWER_KEYS)]  # fmt: skip
        subjects.append({"id": "viewers", "usernames": viewers})
        policies.append({"rules": ["viewer-listen", "viewer-receive"], "subjects": ["viewers"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(
    actor_ids: list[str], credentials: str, certificate: str, key: str, listen: str, viewers: list[str] | None = None
) -> dict[str, Any]:
    """The whole router config: TLS listener, passwords, and :func:`access_control`."""
    return {
        "mode": "router",
        "listen": {"endpoints": [listen], "exit_on_failure": True},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": certificate, "listen_private_key": key}},
            "auth": {"usrpwd": {"dictionary_file": credentials}},
        },
        "access_control": access_control(actor_ids, viewers),
    }


def update_credentials(path: Path, users: list[str]) -> list[str]:
    """Add a random password for every user missing from ``path``; return the added users."""
    lines = path.read_text().splitlines() if path.exists() else []
    known = {line.split(":", 1)[0] for line in lines if ":" in line}
    added = [u for u in users if u not in known]
    lines += [f"{u}:{secrets.token_urlsafe(18)}" for u in added]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("".join(line + "\n" for line in lines))
    os.chmod(path, 0o600)
    return added


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--actors", required=True, help="comma-separated actor ids, each its own account")
    parser.add_argument("--viewers", default="viewer",
                        help="comma-separated read-only accounts that may only watch the stats (default: viewer; '' for none)")  # fmt: skip
    parser.add_argument("--out", required=True, help="where to write the router config (JSON, valid JSON5)")
    parser.add_argument("--credentials", default="secrets/credentials.txt", help="password file to create or extend")
    parser.add_argument("--certificate", default="certs/router.crt", help="the router's TLS certificate")
    parser.add_argument("--key", default="certs/router.key", help="the router's TLS private key")
    parser.add_argument("--listen", default="tls/127.0.0.1:7447", help="the router's endpoint")


def certificate_recipe(certificate: Path, key: Path, listen: str) -> list[str]:
    """The shell commands that make ``certificate`` and ``key`` (deploy/README.md, "TLS"):
    a small CA beside the certificate (rustls refuses a bare self-signed one) and a router
    certificate it signs (with the CA there, if ``ca.crt`` and ``ca.key`` exist), naming ``localhost``, ``127.0.0.1`` and the host ``listen`` names
    (a wildcard address names none: add the names clients connect to)."""
    host = listen.partition("/")[2].rpartition(":")[0].strip("[]")
    names = ["DNS:localhost", "IP:127.0.0.1"]
    if host and host not in ("0.0.0.0", "::", "127.0.0.1", "localhost"):
        names.append(f"{'IP' if host.replace('.', '').isdigit() or ':' in host else 'DNS'}:{host}")
    folder = certificate.parent
    ca_key, ca, csr, ext = (shlex.quote(str(folder / n)) for n in ("ca.key", "ca.crt", "router.csr", "router.ext"))
    cert, router_key = shlex.quote(str(certificate)), shlex.quote(str(key))
    extensions = f"subjectAltName={','.join(names)}\\nbasicConstraints=CA:FALSE\\nkeyUsage=digitalSignature,keyEncipherment\\nextendedKeyUsage=serverAuth\\n"
    folders = " ".join(dict.fromkeys(shlex.quote(str(p)) for p in (folder, key.parent)))
    have_ca = (folder / "ca.crt").is_file() and (folder / "ca.key").is_file()
    return [
        f"mkdir -p {folders}",
        *([] if have_ca else [  # a CA there already signs this certificate too
            f'openssl req -x509 -newkey rsa:3072 -nodes -days 365 -keyout {ca_key} -out {ca} -subj "/CN=scenaug CA"']),
        f'openssl req -newkey rsa:3072 -nodes -keyout {router_key} -out {csr} -subj "/CN=learner-host"',
        f"printf '{extensions}' > {ext}",
        f"openssl x509 -req -in {csr} -CA {ca} -CAkey {ca_key} -CAcreateserial -days 365 -out {cert} -extfile {ext}",
        f"chmod 600 {ca_key} {router_key}",
    ]


def _names(text: str) -> list[str]:
    return [a.strip() for a in text.split(",") if a.strip()]


def run(args: argparse.Namespace) -> int:
    actors, viewers = _names(args.actors), _names(args.viewers)
    if not actors:
        raise ConfigError("--actors: name at least one actor id")
    config = router_config(actors, args.credentials, args.certificate, args.key, args.listen, viewers)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(config, indent=2) + "\n")
    added = update_credentials(Path(args.credentials), [*RESERVED, *actors, *viewers])
    print(f"wrote {out} ({len(actors)} actor, {len(viewers)} viewer accounts); passwords added to {args.credentials} for: "
          f"{', '.join(added) or 'nobody (all present)'}")  # fmt: skip
    print(f"each account's password is its line in {args.credentials}, e.g. {actors[0]}'s: "
          f"sed -n 's/^{actors[0]}://p' {shlex.quote(args.credentials)}")  # fmt: skip
    certificate, key = Path(args.certificate), Path(args.key)
    missing = [str(p) for p in (certificate, key) if not p.is_file()]
    if missing and args.listen.startswith("tls/"):
        print(f"{' and '.join(missing)} must be made before the router starts (no such file; "
              "deploy/README.md, \"TLS\"); these commands make a CA beside the certificate and sign it:")
        print("".join(f"  {line}\n" for line in certificate_recipe(certificate, key, args.listen)), end="")
        print(f"then give clients {certificate.parent / 'ca.crt'} (transport/link/tls/root_ca_certificate); keep ca.key offline")
    return 0
