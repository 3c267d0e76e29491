"""The Zenoh session of the Python interop peers: a peer that connects to one explicit
endpoint, listens nowhere and scouts for nobody (multicast and gossip off), as the project's
network rules ask."""

import zenoh


def open_peer(connect: str) -> "zenoh.Session":
    """A Zenoh peer session connected to `connect` (e.g. tcp/127.0.0.1:7447)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["{connect}"]')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)
