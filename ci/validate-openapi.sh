#!/usr/bin/env bash
# Validates api/openapi.json against the OpenAPI 3.1 meta-schema (openapi-spec-validator),
# so that strict client generators accept the document. The document itself is generated
# from the Rust types and kept current by tests/service.rs; this checks its form.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! python3 -c 'import openapi_spec_validator' 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check 'openapi-spec-validator>=0.7,<0.10'
fi
python3 -m openapi_spec_validator --schema 3.1 --errors all api/openapi.json
