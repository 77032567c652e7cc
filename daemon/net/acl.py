"""The Zenoh access-control section (``access_control``) for one ttc-assist namespace.

Model: ``default_permission: "deny"``; every identity (a Zenoh *subject*) gets exactly what its
role needs, nothing else:

===========  =====================================================================================
role         may (ingress, i.e. what the ACL-enforcing instance accepts FROM that identity)
===========  =====================================================================================
device       put ``device/cmd_vel``, ``device/state``; subscribe ``assist/force``, ``robot/odom``,
             ``robot/movers`` (the simulated subject's camera shows the robot's movers)
robot        put ``robot/odom``, ``robot/scan``, ``robot/event``, ``robot/movers`` (simulation truth);
             subscribe ``device/cmd_vel``
assist       put ``assist/force``, ``assist/debug``; subscribe ``robot/scan``, ``robot/odom``,
             ``device/cmd_vel`` (the conventional method works on the commanded velocity)
(each node)  declare its queryables ``{node}/status``, ``{node}/config/**``, ``{node}/net`` and
             reply on ``{node}/**``; declare its liveliness token ``alive/{node}``; query
             ``*/net`` (the latency probe)
monitor      liveliness query ``alive/*``; query ``*/status`` and ``*/net`` (``ttc-assist status``)
operator     what monitor may, plus query ``*/config/**`` (``ttc-assist get`` and ``set``)
observer     what monitor may, plus subscribe ``**`` (recorders, visualisation)
===========  =====================================================================================

and one egress rule: the enforcing instance may *send* every kind of message on ``{ns}/**`` to
the known identities (to nobody else).  Egress must be allowed explicitly because the default is
deny: without it a router accepts the device's ``cmd_vel`` and then drops it on the way to the
robot (verified with zenoh 1.10).  What a legitimate identity receives is still bounded, by the
subscriptions and queries its ingress rules let it declare.

Zenoh facts this relies on (zenoh 1.10, checked by experiment and ``tests/test_net_acl.py``):

* the message kinds are ``put``, ``delete``, ``declare_subscriber``, ``query``,
  ``declare_queryable``, ``reply``, ``liveliness_token``, ``declare_liveliness_subscriber``,
  ``liveliness_query``; declaring a subscriber or a queryable is itself a message that must be
  allowed (a robot allowed nothing but to *receive* ``cmd_vel`` never gets one: its subscriber
  declaration is dropped);
* a rule matches a message when the message's key expression is included in one of the rule's
  key expressions (a superset such as a query on ``{ns}/**`` does not match a rule on
  ``{ns}/*/status``);
* within one subject the lists are ANDed across kinds and ORed within a list; explicit deny >
  explicit allow > default;
* the ACL is read when the session opens: it cannot change at run time (restart the instance).

Identities (how a remote instance is matched to a subject): ``usernames`` (Zenoh user/password
authentication, ``transport/auth/usrpwd``), ``cert_common_names`` (the CN of the certificate
the remote presents on a ``tls/`` link; needs mutual TLS so that clients present one), or
``interfaces`` (the local network interface the remote is reached through — identifies a cable
or VLAN, not a sender: everybody on that interface gets the role).
"""

from __future__ import annotations

import json
from typing import Iterable, Mapping

NODE_ROLES = ("device", "robot", "assist")
CLI_ROLES = ("monitor", "operator", "observer")
ROLES = NODE_ROLES + CLI_ROLES
IDENTITY_KINDS = ("usernames", "cert_common_names", "interfaces")

MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)

# what each node publishes and subscribes to (suffixes under the namespace; the key table in README "The running system")
PUTS = {
    "device": ("device/cmd_vel", "device/state"),
    "robot": ("robot/odom", "robot/scan", "robot/event", "robot/movers"),
    "assist": ("assist/force", "assist/debug"),
}
SUBSCRIBES = {
    "device": ("assist/force", "robot/odom", "robot/movers"),  # movers: what its subject's camera shows
    "robot": ("device/cmd_vel",),
    "assist": ("robot/scan", "robot/odom", "device/cmd_vel"),  # cmd_vel: the conventional method's input
}
NET_SUFFIX = "net"  # {ns}/{node}/net: the latency probe (daemon.net.probe)


def _rule(rid: str, messages: Iterable[str], keys: Iterable[str], flows=("ingress",), permission="allow") -> dict:
    return {
        "id": rid,
        "permission": permission,
        "flows": list(flows),
        "messages": list(messages),
        "key_exprs": list(keys),
    }


def rules(ns: str) -> list[dict]:
    """Every rule of the model, for namespace ``ns``."""
    out: list[dict] = []
    for n in NODE_ROLES:
        out += [
            _rule(f"{n}-put", ["put"], [f"{ns}/{k}" for k in PUTS[n]]),
            _rule(f"{n}-subscribe", ["declare_subscriber"], [f"{ns}/{k}" for k in SUBSCRIBES[n]]),
            _rule(
                f"{n}-serve",
                ["declare_queryable"],
                [f"{ns}/{n}/status", f"{ns}/{n}/config/**", f"{ns}/{n}/{NET_SUFFIX}"],
            ),
            _rule(f"{n}-reply", ["reply"], [f"{ns}/{n}/**"]),
            _rule(f"{n}-alive", ["liveliness_token"], [f"{ns}/alive/{n}"]),
        ]
    out += [
        _rule("probe", ["query"], [f"{ns}/*/{NET_SUFFIX}"]),
        _rule("status", ["query"], [f"{ns}/*/status", f"{ns}/*/{NET_SUFFIX}"]),
        _rule("alive", ["liveliness_query"], [f"{ns}/alive/*"]),
        _rule("parameters", ["query"], [f"{ns}/*/config/**"]),
        _rule("record", ["declare_subscriber"], [f"{ns}/**"]),
        _rule("deliver", MESSAGES, [f"{ns}/**"], flows=("egress",)),
    ]
    return out


def policies(roles: Iterable[str]) -> list[dict]:
    roles = list(roles)
    nodes = [r for r in roles if r in NODE_ROLES]
    out = [
        {
            "id": f"{n}",
            "rules": [f"{n}-put", f"{n}-subscribe", f"{n}-serve", f"{n}-reply", f"{n}-alive"],
            "subjects": [n],
        }
        for n in nodes
    ]
    if nodes:
        out.append({"id": "nodes-probe", "rules": ["probe"], "subjects": nodes})
    clis = [r for r in roles if r in CLI_ROLES]
    if clis:
        out.append({"id": "cli-status", "rules": ["status", "alive"], "subjects": clis})
    if "operator" in roles:
        out.append({"id": "operator-parameters", "rules": ["parameters"], "subjects": ["operator"]})
    if "observer" in roles:
        out.append({"id": "observer-record", "rules": ["record"], "subjects": ["observer"]})
    if roles:
        out.append({"id": "deliver-to-known", "rules": ["deliver"], "subjects": roles})
    return out


def identities(kind: str, values: Mapping[str, Iterable[str]] | None = None) -> dict[str, dict[str, list[str]]]:
    """``{role: {kind: [values]}}``.  For usernames and certificate CNs the default value of a
    role is its own name (user ``device``, CN ``device``, ...); interfaces must be given (a role
    without interfaces is left out: it gets no permission at all)."""
    if kind not in IDENTITY_KINDS:
        raise ValueError(f"identity kind must be one of {', '.join(IDENTITY_KINDS)}; got {kind!r}")
    values = dict(values or {})
    unknown = sorted(set(values) - set(ROLES))
    if unknown:
        raise ValueError(f"unknown role(s) {', '.join(unknown)} (roles: {', '.join(ROLES)})")
    out = {}
    for role in ROLES:
        v = list(values.get(role, [] if kind == "interfaces" else [role]))
        if v:
            out[role] = {kind: v}
    return out


def access_control(ns: str, subjects: Mapping[str, Mapping[str, Iterable[str]]]) -> dict:
    """The ``access_control`` section: ``subjects`` maps a role to its identity lists, e.g.
    ``{"device": {"cert_common_names": ["device"]}}`` (see :func:`identities`)."""
    if not ns or "*" in ns or ns.startswith("/") or ns.endswith("/"):
        raise ValueError(f"namespace must be a plain key prefix such as ttc/robot0; got {ns!r}")
    unknown = sorted(set(subjects) - set(ROLES))
    if unknown:
        raise ValueError(f"unknown role(s) {', '.join(unknown)} (roles: {', '.join(ROLES)})")
    subj = []
    for role in ROLES:
        if role not in subjects:
            continue
        entry = {"id": role}
        for kind, vals in subjects[role].items():
            if kind not in IDENTITY_KINDS:
                raise ValueError(f"{role}: identity kind must be one of {', '.join(IDENTITY_KINDS)}; got {kind!r}")
            vals = list(vals)
            if not vals:
                raise ValueError(f"{role}: empty {kind} list (it would be a wildcard: everybody)")
            entry[kind] = vals
        if len(entry) == 1:
            raise ValueError(f"{role}: no identity given (an empty subject matches every instance)")
        subj.append(entry)
    roles = [s["id"] for s in subj]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules(ns),
        "subjects": subj,
        "policies": policies(roles),
    }


def to_json5(section: dict, comment: str = "") -> str:
    """A Zenoh configuration file holding only ``access_control`` (JSON is valid JSON5)."""
    head = "".join(f"// {line}\n".replace("// \n", "//\n") for line in comment.splitlines()) if comment else ""
    return head + json.dumps({"access_control": section}, indent=2) + "\n"
