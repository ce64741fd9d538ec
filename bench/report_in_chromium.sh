#!/usr/bin/env bash
# Renders a touchtrack report in headless Chromium and checks that every embedded image decoded.
# Usage: bench/report_in_chromium.sh [REPORT_HTML]   (default: runs `touchtrack demo` first)
# Installs Chromium from Debian when it is missing (needs root or sudo).
set -euo pipefail
cd "$(dirname "$0")/.."
report="${1:-}"
if [ -z "$report" ]; then
  cargo run --release --quiet -- demo --out target/report-check
  report=target/report-check/report/report.html
fi
[ -f "$report" ] || { echo "no report at $report" >&2; exit 1; }
browser="$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)"
if [ -z "$browser" ]; then
  sudo_cmd=""; [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq && $sudo_cmd apt-get install -y -qq chromium >/dev/null
  browser="$(command -v chromium)"
fi
abs="$(cd "$(dirname "$report")" && pwd)/$(basename "$report")"
dom="$("$browser" --headless --no-sandbox --disable-gpu --virtual-time-budget=10000 --dump-dom "file://$abs" 2>/dev/null)"
state="$(printf '%s' "$dom" | grep -o 'data-images="[^"]*"' | head -1)"
expected="$(grep -o 'src="data:image/png;base64,' "$report" | wc -l)"
echo "chromium: $state (images in the file: $expected)"
[ "$state" = "data-images=\"$expected/$expected\"" ] && [ "$expected" -gt 0 ] || { echo "FAIL: not every image rendered" >&2; exit 1; }
"$browser" --headless --no-sandbox --disable-gpu --window-size=1200,3000 --screenshot="$(dirname "$abs")/report.png" "file://$abs" >/dev/null 2>&1 || true
echo "ok: every image rendered; screenshot $(dirname "$abs")/report.png"
