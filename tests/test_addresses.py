"""No test, bench or shipped configuration points at a non-loopback address.

Why: rig.yaml once shipped the interrogator's guessed address (a private-range IP), so the
rig default opened a TCP connection to whatever answered there. Devices that are "not
attached" in tests are absent local resources (closed 127.0.0.1 ports, missing interfaces
and ttys). This scans every IPv4 literal in config/, tests/, bench/ and the packages.
"""

from __future__ import annotations

import ipaddress
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DIRS = ("config", "tests", "bench", "tdct_ros", "tdct_model", "hw_drivers", "scripts")
# a dotted quad not inside a longer dotted run (version strings such as 1.6.42.0.1)
QUAD = re.compile(r"(?<![\d.])(\d{1,3}\.\d{1,3}\.\d{1,3}\.\d{1,3})(?![\d.])")
# dotted quads that are not addresses: section numbers of a standard
NOT_ADDRESSES = {("hw_drivers/sim/canopen402_sim.py", "7.2.8.3")}  # CiA 301 7.2.8.3


def _files():
    for d in DIRS:
        for path in sorted((ROOT / d).rglob("*")):
            if path.is_file() and path.suffix in {".py", ".yaml", ".yml", ".sh", ""} \
                    and "__pycache__" not in path.parts and path != Path(__file__).resolve():
                yield path


def test_only_loopback_addresses_in_code_and_configs():
    bad = []
    for path in _files():
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            for text in QUAD.findall(line):
                if (str(path.relative_to(ROOT)), text) in NOT_ADDRESSES:
                    continue
                try:
                    ip = ipaddress.ip_address(text)
                except ValueError:
                    continue
                if not (ip.is_loopback or ip.is_unspecified):
                    bad.append(f"{path.relative_to(ROOT)}:{n}: {text}")
    assert not bad, "non-loopback addresses:\n" + "\n".join(bad)


def test_shipped_fbgs_hosts_are_unset_or_loopback():
    for name in ("rig.yaml", "sim.yaml"):
        data = yaml.safe_load((ROOT / "config" / name).read_text())
        host = data["/tdct/fbgs"]["ros__parameters"].get("host", "")
        assert host in ("", "127.0.0.1", "localhost"), f"{name}: host {host!r}"
