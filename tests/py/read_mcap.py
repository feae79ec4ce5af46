#!/usr/bin/env python3
"""Independent MCAP reader for dexrig's end-to-end tests (the Python `mcap` package, not our
Rust code). Prints one JSON object:

  {"summary": bool, "topics": {topic: {"schema": name, "encoding": enc, "count": n}},
   "decoded": {topic: {...fields of the first message...}}, "poses": [first/last /fit/poses]}

With --recover FILE (a file without summary), reads linearly as far as it goes:

  {"counts": {topic: n}, "poses": [[sequence, cameras_present], ...], "stopped_by": error}

Protobuf messages (Foxglove schemas) are decoded with mcap-protobuf-support from the schema
stored in the file; JSON messages with json.loads.
"""
import json
import sys

from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory


def recover(path):
    """A file whose writer was killed has no summary or footer: read it linearly, as far as it
    goes, and count the messages per topic."""
    counts = {}
    poses = []
    error = None
    with open(path, "rb") as f:
        try:
            for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if channel.topic == "/fit/poses":
                    body = json.loads(message.data)
                    poses.append([body["sequence"], body["cameras_present"]])
        except Exception as e:  # the cut-off last chunk
            error = f"{type(e).__name__}: {e}"
    print(json.dumps({"counts": counts, "poses": poses, "stopped_by": error}))


def main(path):
    out = {"summary": False, "topics": {}, "decoded": {}, "poses": []}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        out["summary"] = summary is not None and summary.statistics is not None
        if summary is not None:
            for ch_id, n in summary.statistics.channel_message_counts.items():
                ch = summary.channels[ch_id]
                sc = summary.schemas[ch.schema_id]
                out["topics"][ch.topic] = {
                    "schema": sc.name,
                    "encoding": ch.message_encoding,
                    "count": n,
                }
        f.seek(0)
        reader = make_reader(f)
        factory = DecoderFactory()
        decoders = {}
        poses = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            decoded = None
            if channel.message_encoding == "protobuf":
                if schema.id not in decoders:
                    decoders[schema.id] = factory.decoder_for("protobuf", schema)
                decoded = decoders[schema.id](message.data)
            if channel.message_encoding == "json":
                body = json.loads(message.data)
                if topic == "/fit/poses":
                    poses.append(body)
                if topic not in out["decoded"]:
                    out["decoded"][topic] = body
            elif topic not in out["decoded"]:
                d = {"log_time": message.log_time, "publish_time": message.publish_time}
                for name in ("width", "height", "encoding", "frame_id", "point_stride"):
                    if hasattr(decoded, name):
                        d[name] = getattr(decoded, name)
                if hasattr(decoded, "data"):
                    d["data_len"] = len(decoded.data)
                if hasattr(decoded, "entities"):
                    d["entities"] = [e.id for e in decoded.entities]
                    d["triangles"] = sum(len(t.indices) // 3 for e in decoded.entities for t in e.triangles)
                if hasattr(decoded, "transforms"):
                    d["children"] = [t.child_frame_id for t in decoded.transforms]
                if hasattr(decoded, "k"):
                    d["k"] = list(decoded.k)
                out["decoded"][topic] = d
        out["poses"] = poses[:1] + poses[-1:]
        out["poses_count"] = len(poses)
    print(json.dumps(out))


if __name__ == "__main__":
    if sys.argv[1] == "--recover":
        recover(sys.argv[2])
    else:
        main(sys.argv[1])
