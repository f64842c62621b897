"""Reads a `pbt record` MCAP file with the official `mcap` package (PyPI) and checks every record
against its schema: the schema name is the versioned pbt type name, its JSON layout gives the
size, and each message's header (sequence, stamp) agrees with the record's sequence and publish
time. Prints one JSON object: counts per topic, the schema names, the summary's statistics and
every problem found.

    python3 read_mcap.py run.mcap
"""
import json
import struct
import sys

from mcap.reader import make_reader


def main(path):
    topics = {}
    problems = []
    layouts = {}
    messages = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            messages += 1
            t = topics.setdefault(
                channel.topic,
                {"schema": schema.name if schema else None, "count": 0,
                 "message_encoding": channel.message_encoding},
            )
            t["count"] += 1
            if schema is None:
                problems.append(f"{channel.topic}: no schema")
                continue
            if schema.encoding != "pbt-layout-json" or channel.message_encoding != "pbt-repr-c":
                problems.append(f"{channel.topic}: encodings {schema.encoding}/{channel.message_encoding}")
            layout = layouts.get(schema.id)
            if layout is None:
                layout = json.loads(schema.data)
                layouts[schema.id] = layout
                if layout["type_name"] != schema.name:
                    problems.append(f"{schema.name}: layout names {layout['type_name']}")
                end = 0
                for field in layout["fields"]:
                    if field["offset"] != end:
                        problems.append(f"{schema.name}: field {field['name']} at {field['offset']}, expected {end}")
                    end = field["offset"] + field["size"]
                if end != layout["size"]:
                    problems.append(f"{schema.name}: fields cover {end} of {layout['size']} bytes")
            if len(message.data) != layout["size"]:
                problems.append(f"{channel.topic}: {len(message.data)} bytes, schema says {layout['size']}")
                continue
            sequence, stamp = struct.unpack_from("<QQ", message.data, 0)
            if sequence & 0xFFFFFFFF != message.sequence or stamp != message.publish_time:
                problems.append(
                    f"{channel.topic}: header ({sequence}, {stamp}) vs record ({message.sequence}, {message.publish_time})")
                if len(problems) > 20:
                    break
    stats = summary.statistics if summary else None
    print(json.dumps({
        "profile": header.profile,
        "library": header.library,
        "messages": messages,
        "statistics_messages": stats.message_count if stats else None,
        "topics": topics,
        "schemas": sorted({l["type_name"] for l in layouts.values()}),
        "problems": problems,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
