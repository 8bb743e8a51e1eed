"""Run the shaping proxy on its own: ``python -m edgeis.netem --target HOST:PORT --network lte``.

Prints ``listening on HOST:PORT`` once ready, then shapes traffic until SIGINT or SIGTERM.
Point the client's zenoh ``connect`` endpoint at the printed address.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys

from edgeis.netem.profiles import PROFILE_NAMES, resolve_profile
from edgeis.netem.proxy import ShapingProxy
from edgeis.runtime import CommandParser


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    return host, int(port)


def _parser() -> argparse.ArgumentParser:
    parser = CommandParser(prog="python -m edgeis.netem", description=__doc__)
    parser.add_argument("--target", type=_host_port, required=True, help="server HOST:PORT")
    parser.add_argument(
        "--listen", type=_host_port, default=("127.0.0.1", 0), help="HOST:PORT (port 0: any)"
    )
    parser.add_argument(
        "--network",
        default="none",
        help=f"profile: {', '.join(PROFILE_NAMES)} or trace:<uplink>[,<downlink>]",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of loss and jitter")
    return parser


async def _serve(args: argparse.Namespace) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    async with ShapingProxy(
        target_host=args.target[0],
        target_port=args.target[1],
        profile=args.profile,
        seed=args.seed,
        listen_host=args.listen[0],
        listen_port=args.listen[1],
    ) as proxy:
        print(f"listening on {args.listen[0]}:{proxy.port}", flush=True)
        await stop.wait()
    stats = proxy.stats
    print(f"uplink {stats.uplink}\ndownlink {stats.downlink}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        args.profile = resolve_profile(args.network)
    except ValueError as error:
        parser.error(str(error))
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_serve(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
