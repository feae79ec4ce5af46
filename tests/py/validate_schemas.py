#!/usr/bin/env python3
"""Validates every JSON message of a dexrig recording against the JSON Schema its channel
carries (the Python `mcap` and `jsonschema` packages, not dexrig's code). Prints one JSON object:

  {"topics": {topic: {"schema": name, "messages": n, "invalid": n}}, "errors": [first 20]}

and exits 1 when any message does not validate, or when a JSON channel has no usable schema.
"""
import json
import sys

import jsonschema
from mcap.reader import make_reader


def main(path):
    topics, errors, validators = {}, [], {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "json":
                continue
            t = topics.setdefault(channel.topic, {
                "schema": schema.name if schema else None, "messages": 0, "invalid": 0})
            t["messages"] += 1
            if schema is None or schema.encoding != "jsonschema":
                t["invalid"] += 1
                if len(errors) < 20:
                    errors.append(f"{channel.topic}: no jsonschema schema")
                continue
            if schema.id not in validators:
                doc = json.loads(schema.data)
                cls = jsonschema.validators.validator_for(doc)
                cls.check_schema(doc)
                validators[schema.id] = cls(doc)
            body = json.loads(message.data)
            problems = list(validators[schema.id].iter_errors(body))
            if problems:
                t["invalid"] += 1
                if len(errors) < 20:
                    p = problems[0]
                    errors.append(f"{channel.topic} ({schema.name}) at "
                                  f"{'/'.join(map(str, p.absolute_path)) or '(root)'}: {p.message}")
    print(json.dumps({"topics": topics, "errors": errors}))
    return 1 if errors or any(t["invalid"] for t in topics.values()) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
