"""Time to refuse or read hostile files (the README's figures for bounded reading).

Run: python benchmarks/bench_hostile.py [--megabytes 64]

* an XML annotation made of one huge token (an attribute of ``--megabytes`` MB): read by
  ``load_kth_xml`` in one pass, against ``xml.etree.ElementTree.parse``'s chunked reading;
* a 142-byte PCD whose header claims a billion values per point: refused before allocation.
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--megabytes", type=int, default=64)
    args = parser.parse_args()
    from pqsr.errors import PqsrError
    from pqsr.io.annotations import load_kth_xml
    from pqsr.io.clouds import read_pcd

    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        data = b"<scenario><a x='" + b"a" * (args.megabytes * 2**20) + b"'/></scenario>"
        (folder / "token.xml").write_bytes(data)
        began = time.perf_counter()
        load_kth_xml(folder / "token.xml")
        ours = time.perf_counter() - began
        began = time.perf_counter()
        ET.parse(io.BytesIO(data))
        chunked = time.perf_counter() - began
        print(
            f"XML, one token of {args.megabytes} MB: load_kth_xml {ours:.2f} s, "
            f"ElementTree.parse {chunked:.2f} s ({chunked / ours:.0f}x)"
        )
        header = (
            b"# .PCD v0.7\nVERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nCOUNT 1000000000\n"
            b"WIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1\n"
        )
        (folder / "bomb.pcd").write_bytes(header)
        began = time.perf_counter()
        try:
            read_pcd(folder / "bomb.pcd")
        except PqsrError as error:
            print(
                f"PCD of {len(header)} bytes claiming 10^9 values a point: refused in "
                f"{time.perf_counter() - began:.3f} s ({error.problem})"
            )


if __name__ == "__main__":
    main()
