"""Networking beyond one host: deployment topologies, the Zenoh router, TLS, access control,
and the latency probe behind ``ttc-assist status``.

* :mod:`daemon.net.acl` — the Zenoh ``access_control`` section for a namespace (who may put,
  subscribe, serve and query what), by usernames, certificate common names or interfaces;
* :mod:`daemon.net.tls` — a throwaway or field PKI with ``openssl`` (CA, one cert per node);
* :mod:`daemon.net.deploy` — renders the ready configurations of every topology (``deploy/``);
* :mod:`daemon.net.probe` — each node answers ``{ns}/{node}/net`` and measures the round trip to
  the others; the CLI collects it (which host every node runs on, link latency between them);
* :mod:`daemon.net.router` — ``ttc-assist router``: a Zenoh session in router mode;
* :mod:`daemon.net.cli` — the commands (``router``, ``acl``, ``certs``, ``net-config``) and
  ``--connect`` for ``status``/``get``/``set``.

Nothing here imports zenoh: sessions come from :class:`daemon.runtime.bus.ZenohBus`.
"""
