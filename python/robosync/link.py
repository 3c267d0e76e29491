"""Frames of robosync's link (docs/frame-format.md), sealed and opened in every channel mode.

``MODES`` = none (also read as plain), chaos, aead, chaos+aead, session, chaos+session. A :class:`Sender` seals the
leader's state (position m, velocity m/s, optional acceleration m/s^2) into bytes; a
:class:`Receiver` opens them and refuses replays, forgeries and frames of another mode, link
or fleet with :class:`FrameRefused` (``.reason``). With a transport of your own -- for
example the ``eclipse-zenoh`` Python client on the key ``robosync/<fleet>/leader/state/<follower>`` -- a
Python program can read a robosync leader or drive robosync followers.

The aead modes take ``psk`` (32 bytes, or the path of a ``robosync keygen`` key file); the
session modes take their keys from a Noise handshake through ``install_session(session_id,
key)`` (this package does not run the handshake itself).
"""

from ._robosync import MODES, FrameRefused, LinkError, Receiver, Sender

__all__ = ["MODES", "Sender", "Receiver", "FrameRefused", "LinkError"]
