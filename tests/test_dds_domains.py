"""The tests' DDS domain blocks: apart, and outside the ephemeral port range."""

from dds_domains import BLOCKS, EPHEMERAL_FROM


def test_the_blocks_are_apart_and_below_the_ephemeral_ports():
    seen: dict[int, str] = {}
    for name, block in BLOCKS.items():
        for d in block:
            assert d not in seen, f"domain {d} in both {seen[d]} and {name}"
            seen[d] = name
            assert 2 <= d < EPHEMERAL_FROM, (name, d)
            # the highest port a participant of this domain takes stays below 32768
            assert 7400 + 250 * d + 250 < 32768, (name, d)
