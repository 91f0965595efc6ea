"""Checks hydrotwin's messages against the JSON Schemas it advertises, with readers that are
not hydrotwin's: Python's `mcap` reader and `jsonschema` validator (PyPI).

    python3 validate_topics.py [--foxglove SCHEMAS.json] [--live LIVE.json] RECORDING.mcap ...

Every message of each recording is validated against the schema of its channel's schema
record; with --live, every message a WebSocket client received (LIVE.json: {"channels": the
advertise op's channels, "messages": [{"channel": id, "payload": message}]}) against the
schema its channel was advertised with. Every record's CRC is checked. Prints {"checked":
{source: {topic: count}}, "schema_names": {source: {topic: name}}, "recordings": {path:
{"library", "metadata": {name: {key: value}}, "attachments": [{"name", "media_type",
"bytes"}], "log_time": [first, last], "publish_equals_log": bool}}, "errors": [...]} and
exits 1 when anything fails. With --foxglove (SCHEMAS.json: {schema name: JSON Schema}, as
Foxglove's `@foxglove/schemas` package publishes them), every message whose channel has one
of those schema names is also validated against Foxglove's own schema, counted under
"foxglove_checked". Every `foxglove.SceneUpdate` is summed up under "scenes": {source: {entity
id: {"frame_ids": [...], "updates": n, and per primitive kind the most in one update; "glb":
whether every model's data is a GLB}}}, and the `foxglove.FrameTransforms` child frames under
"tf_frames": {source: [...]}.
"""

import base64

import json
import sys

from jsonschema import Draft202012Validator
from mcap.reader import make_reader


def validator(schema_text, errors, where):
    try:
        schema = json.loads(schema_text)
        Draft202012Validator.check_schema(schema)
        return Draft202012Validator(schema)
    except Exception as e:  # a schema that is not one is an error, not a crash
        errors.append(f"{where}: bad schema: {e}")
        return None


def check(v, message, errors, where):
    for e in v.iter_errors(message):
        if len(errors) < 50:
            errors.append(f"{where}: {e.message} at {list(e.absolute_path)}")


PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def summarise(scenes, frames, name, payload):
    """Adds a SceneUpdate or FrameTransforms message to its source's summary."""
    if name == "foxglove.FrameTransforms":
        for t in payload.get("transforms", []):
            if t.get("child_frame_id") not in frames:
                frames.append(t.get("child_frame_id"))
    if name != "foxglove.SceneUpdate":
        return
    for e in payload.get("entities", []):
        s = scenes.setdefault(e.get("id"), {"frame_ids": [], "updates": 0, "glb": True})
        s["updates"] += 1
        if e.get("frame_id") not in s["frame_ids"]:
            s["frame_ids"].append(e.get("frame_id"))
        for kind in PRIMITIVES:
            s[kind] = max(s.get(kind, 0), len(e.get(kind, [])))
        for m in e.get("models", []):
            data = base64.b64decode(m.get("data", ""))
            s["glb"] = s["glb"] and data[:4] == b"glTF" and m.get("media_type") == "model/gltf-binary"


def main(argv):
    live, official = None, {}
    if len(argv) >= 2 and argv[0] == "--foxglove":
        with open(argv[1]) as f:
            official = {name: Draft202012Validator(schema) for name, schema in json.load(f).items()}
        argv = argv[2:]
    if len(argv) >= 2 and argv[0] == "--live":
        live, argv = argv[1], argv[2:]
    foxglove_checked = {}
    checked, names, errors, recordings = {}, {}, [], {}
    scenes, tf_frames = {}, {}
    for path in argv:
        counts, seen = checked.setdefault(path, {}), names.setdefault(path, {})
        validators = {}
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            described = recordings.setdefault(path, {})
            described["library"] = reader.get_header().library
            described["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            described["attachments"] = [
                {"name": a.name, "media_type": a.media_type, "bytes": len(a.data)}
                for a in reader.iter_attachments()
            ]
            times, same = [], True
            for schema, channel, message in reader.iter_messages():
                times.append(message.log_time)
                same = same and message.publish_time == message.log_time
                if channel.id not in validators:
                    seen[channel.topic] = schema.name
                    validators[channel.id] = validator(
                        schema.data.decode(), errors, f"{path} {channel.topic}"
                    )
                v = validators[channel.id]
                if v is None:
                    continue
                payload = json.loads(message.data)
                check(v, payload, errors, f"{path} {channel.topic} at {message.log_time}")
                summarise(scenes.setdefault(path, {}), tf_frames.setdefault(path, []), schema.name, payload)
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if schema.name in official:
                    check(official[schema.name], payload, errors, f"{path} {channel.topic} (Foxglove's {schema.name})")
                    key = f"{path} {schema.name}"
                    foxglove_checked[key] = foxglove_checked.get(key, 0) + 1
            described["log_time"] = [min(times), max(times)] if times else None
            described["publish_equals_log"] = same
    if live is not None:
        with open(live) as f:
            stream = json.load(f)
        counts, seen = checked.setdefault("live", {}), names.setdefault("live", {})
        channels = {}
        for c in stream["channels"]:
            if c.get("schemaEncoding") != "jsonschema":
                errors.append(f"live {c['topic']}: schema encoding {c.get('schemaEncoding')!r}")
                continue
            seen[c["topic"]] = c["schemaName"]
            channels[c["id"]] = (c["topic"], validator(c["schema"], errors, f"live {c['topic']}"))
        for m in stream["messages"]:
            topic, v = channels.get(m["channel"], (None, None))
            if topic is None:
                errors.append(f"live: a message on channel {m['channel']}, never advertised")
                continue
            if v is None:
                continue
            check(v, m["payload"], errors, f"live {topic}")
            counts[topic] = counts.get(topic, 0) + 1
            name = seen.get(topic)
            summarise(scenes.setdefault("live", {}), tf_frames.setdefault("live", []), name, m["payload"])
            if name in official:
                check(official[name], m["payload"], errors, f"live {topic} (Foxglove's {name})")
                key = f"live {name}"
                foxglove_checked[key] = foxglove_checked.get(key, 0) + 1
    print(json.dumps({"checked": checked, "schema_names": names, "recordings": recordings,
                      "foxglove_checked": foxglove_checked, "scenes": scenes,
                      "tf_frames": tf_frames, "errors": errors}))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
