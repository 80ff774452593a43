#!/usr/bin/env bash
# Installs the external tools some tests drive (idempotent). The tests themselves say
# which tool they need; with EXCAVATOR_DYN_REQUIRE_TOOLS=1 (CI) a missing tool fails them.
# Quick when everything is already there: each step checks first.
set -euo pipefail
cd "$(dirname "$0")/.."

apt_updated=0
apt_install() {
  if [ "$apt_updated" = 0 ]; then
    apt-get update -qq
    apt_updated=1
  fi
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

# The web page's end-to-end test (tests/browser.rs, tests/e2e/): the system's headless
# Chromium, driven by playwright-core from npm (never a browser downloaded by playwright).
if [ ! -x /usr/bin/chromium ]; then
  echo "installing chromium"
  apt_install chromium
fi
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "installing node and npm"
  apt_install nodejs npm
fi
want=$(node -p "require('./tests/e2e/package-lock.json').packages['node_modules/playwright-core'].version")
have=$(node -p "try { require('./tests/e2e/node_modules/playwright-core/package.json').version } catch { '' }")
if [ "$want" != "$have" ]; then
  echo "installing playwright-core $want (npm ci --prefix tests/e2e)"
  PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --prefix tests/e2e --no-audit --no-fund --loglevel=error
fi
echo "test tools: $(/usr/bin/chromium --version 2>/dev/null | head -1), node $(node --version), playwright-core $want"
