"""Security of a distributed show: who may command, whose state is whose, who may connect.

* :mod:`~showctl.security.keyring`: key directories (``showctl keys make``): every party's Ed25519
  signing key and TLS certificate, and the public bundle.
* :mod:`~showctl.security.envelope`: the signed envelope (key, show hash, epoch, seq, payload).
* :mod:`~showctl.security.window` and :mod:`~showctl.security.rate`: the anti-replay window and the
  verification budget of one stream.
* :mod:`~showctl.security.verifier`: the receiving side's checks and the rejection counts/alarms.
* :mod:`~showctl.security.certs` and :mod:`~showctl.security.transport`: Zenoh mutual TLS and access
  control.

The threat model and the decisions: ``docs/security.md``. Pure core: no printing; clocks injected.
"""

from showctl.security.envelope import Sealer
from showctl.security.errors import KeyringError, SecurityError
from showctl.security.keyring import CONDUCTOR, Keyring, PublicBundle, load_keyring, make_keyring
from showctl.security.verifier import Alarm, Rejections, Verifier

__all__ = ["CONDUCTOR", "Alarm", "Keyring", "KeyringError", "PublicBundle", "Rejections", "Sealer", "SecurityError",
           "Verifier", "load_keyring", "make_keyring"]
