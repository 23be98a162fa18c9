"""``--meshcat``: drawing a run live in Meshcat on localhost (simulate, hil)."""

from __future__ import annotations

import argparse
import socket

from drake_mpccbf.cli.arguments import int_at_least
from drake_mpccbf.cli.messages import UsageError


def add_live_view_options(command: argparse.ArgumentParser) -> None:
    """``--meshcat`` and ``--meshcat-port``."""
    command.add_argument("--meshcat", action="store_true", help="draw the run live in Meshcat on localhost")
    command.add_argument(
        "--meshcat-port",
        type=int_at_least(1024, 65535),  # Meshcat refuses the privileged ports
        default=None,
        help="Meshcat's port (default: first free from 7000)",
    )


def check_meshcat_port(args: argparse.Namespace) -> None:
    """UsageError naming --meshcat-port when ``--meshcat`` is to serve on a port that is already taken."""
    if not args.meshcat or args.meshcat_port is None:
        return
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", args.meshcat_port))
        except OSError as error:
            raise UsageError(
                f"--meshcat-port {args.meshcat_port}: cannot serve on it ({error.strerror or error}); "
                "choose another port, or leave it out for the first free one from 7000"
            ) from None


def start_meshcat(args: argparse.Namespace):
    """A Meshcat server on localhost when ``--meshcat`` is given (else None)."""
    if not args.meshcat:
        return None
    from pydrake.geometry import Meshcat, MeshcatParams

    meshcat = Meshcat(MeshcatParams(host="localhost", port=args.meshcat_port))
    print(f"live view: open {meshcat.web_url()} (the run is paced to wall-clock time)", flush=True)
    return meshcat
