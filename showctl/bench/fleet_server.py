"""Virtual MAVLink drones at a show's homes, in a process of their own (``showctl bench fly --fleet``).

``python -m showctl.bench.fleet_server SHOW --port P --fleet-out FLEET.yaml --serve-s S`` serves one
ArduCopter look-alike per drone of SHOW on udp 127.0.0.1:P+i, writes the FLEET.yaml that reaches
them (written last, so its existence says the drones are up) and stops after S seconds or SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="showctl.bench.fleet_server")
    ap.add_argument("show", type=Path)
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--fleet-out", type=Path, required=True)
    ap.add_argument("--faults", default="ideal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--serve-s", type=float, default=300.0)
    a = ap.parse_args(argv)
    os.environ.setdefault("MAVLINK20", "1")

    from showctl.choreo import load_show
    from showctl.virtual import VirtualDrones, fleet_yaml

    show = load_show(a.show)
    yaw0 = show.trajectories.evaluate(show.start_s, 0)[:, 3]
    server = VirtualDrones(show.n_drones, a.port, profile=show.profile, faults=a.faults, seed=a.seed,
                           homes_m=show.homes_m, initial_yaw_rad=yaw0, estimator_start_s=0.0)
    server.start()
    text = fleet_yaml(show.n_drones, a.port, show.profile.command_mode, show.profile.name, 1, "127.0.0.1",
                      names=list(show.drone_names))
    tmp = a.fleet_out.with_suffix(".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, a.fleet_out)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        done.wait(a.serve_s)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
