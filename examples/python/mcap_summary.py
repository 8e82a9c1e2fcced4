#!/usr/bin/env python3
"""Decode every message of a Flatland MCAP recording with the reference
readers (Foxglove's `mcap` and `mcap-protobuf-support` packages), and print
what each channel holds as one JSON object.

    pip install mcap mcap-protobuf-support
    flatland record --out run.mcap              # Ctrl-C to stop
    python3 examples/python/mcap_summary.py run.mcap
    python3 examples/python/mcap_summary.py --stream run.mcap

The schemas travel in the file (protobuf FileDescriptorSets), so nothing
from this repository is needed to read it. `--stream` reads record by
record without the summary section: a file whose recorder was killed
outright reads up to its last complete chunk, and "truncated" says where it
stopped.
"""

import argparse
import json
import sys

from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--stream", action="store_true", help="read without the summary section")
    args = ap.parse_args()
    channels = {}
    total, mismatched, error = 0, 0, None
    with open(args.file, "rb") as f:
        factories = [DecoderFactory()]
        reader = (
            NonSeekingReader(f, decoder_factories=factories)
            if args.stream
            else make_reader(f, decoder_factories=factories)
        )
        try:
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False
            ):
                c = channels.setdefault(
                    channel.topic,
                    {"schema": schema.name if schema else "", "messages": 0, "stamped": 0},
                )
                c["messages"] += 1
                total += 1
                if schema is None or decoded.DESCRIPTOR.full_name != schema.name:
                    mismatched += 1
                if getattr(decoded, "stamp", 0.0) > 0.0:
                    c["stamped"] += 1
        except Exception as e:  # a file cut short ends in a partial record
            error = f"{type(e).__name__}: {e}"
    print(
        json.dumps(
            {
                "channels": channels,
                "messages": total,
                "mismatched": mismatched,
                "truncated": error is not None,
                "error": error,
            }
        )
    )
    return 0 if error is None or args.stream else 1


if __name__ == "__main__":
    sys.exit(main())
