#!/usr/bin/env python3
"""Checks the server's OpenAPI document with the tools a client generator would trust.

Usage: openapi_check.py OPENAPI_JSON NAME=INSTANCE_JSON ... [!NAME=INSTANCE_JSON ...]

The document must pass openapi-spec-validator; each NAME=FILE instance must validate against the
document's schema `components/schemas/NAME` (JSON Schema 2020-12, references resolved within the
document), and each !NAME=FILE instance must NOT (so the schemas are known to constrain). Prints
one line per check; exits 1 on the first failure.
"""

import json
import sys

import jsonschema
from openapi_spec_validator import validate


def main():
    with open(sys.argv[1]) as f:
        document = json.load(f)
    validate(document)
    print("openapi-spec-validator: valid OpenAPI", document["openapi"])
    for arg in sys.argv[2:]:
        must_fail = arg.startswith("!")
        name, path = arg.lstrip("!").split("=", 1)
        with open(path) as f:
            instance = json.load(f)
        # The schema is the document itself entered at the named component, so that every
        # "#/components/schemas/..." reference resolves against the document.
        schema = dict(document, **{"$ref": f"#/components/schemas/{name}"})
        validator = jsonschema.Draft202012Validator(schema)
        errors = list(validator.iter_errors(instance))
        if must_fail and not errors:
            sys.exit(f"{path} validated against {name}, but it must not")
        if not must_fail and errors:
            best = jsonschema.exceptions.best_match(errors)
            sys.exit(f"{path} does not validate against {name}: {best.message} at {list(best.absolute_path)}")
        print(f"{path}: {'refused' if must_fail else 'valid'} as {name}")


if __name__ == "__main__":
    main()
