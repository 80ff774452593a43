#!/usr/bin/env bash
# Installs the external tools some tests drive (idempotent). The tests themselves say
# which tool they need; with EXCAVATOR_DYN_REQUIRE_TOOLS=1 (CI) a missing tool fails them.
set -euo pipefail
echo "(no external tools needed yet)"
