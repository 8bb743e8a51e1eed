"""The device mix of a load test: ``wifi-5ghz:5,lte:3`` -> which link each device gets."""

from __future__ import annotations

from dataclasses import dataclass

from edgeis.netem.profiles import resolve_profile


@dataclass(frozen=True, kw_only=True)
class MixEntry:
    """``count`` devices on the netem profile ``network``."""

    network: str
    count: int

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"{self.network}: a mix entry needs >= 1 device, got {self.count}")
        resolve_profile(self.network)  # raises ValueError for an unknown profile


def parse_mix(text: str) -> tuple[MixEntry, ...]:
    """Parse ``PROFILE:COUNT[,PROFILE:COUNT...]`` (a bare ``PROFILE`` counts 1).

    Profiles may themselves contain ``:`` (``trace:PATH``): the count is after the last one.
    """
    entries = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            raise ValueError(f"empty entry in the mix {text!r}")
        network, sep, count = part.rpartition(":")
        if not sep or not count.isdigit():
            network, count = part, "1"
        entries.append(MixEntry(network=network, count=int(count)))
    return tuple(entries)


def assign_networks(mix: tuple[MixEntry, ...], clients: int) -> list[str]:
    """The network of each of ``clients`` devices: the mix's proportions, interleaved.

    A mix totalling ``clients`` is used as written; another total is scaled (largest
    remainder), so ``wifi-5ghz:5,lte:3`` gives 10 + 6 devices at 16 clients. Devices are
    interleaved by profile so that the first ones of a ramp stage span the mix.
    """
    if clients < 1:
        raise ValueError(f"clients must be >= 1, got {clients}")
    total = sum(e.count for e in mix)
    exact = [e.count * clients / total for e in mix]
    counts = [int(x) for x in exact]
    by_remainder = sorted(range(len(mix)), key=lambda i: (counts[i] - exact[i], i))
    for i in by_remainder[: clients - sum(counts)]:
        counts[i] += 1
    networks: list[str] = []
    left = counts[:]
    while any(left):
        for i, entry in enumerate(mix):
            if left[i]:
                networks.append(entry.network)
                left[i] -= 1
    return networks
