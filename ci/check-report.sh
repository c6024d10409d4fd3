#!/usr/bin/env bash
# Opens the report page (`replicate report`) in headless Chromium and fails unless it rendered:
# at least one image, every image loaded (complete, naturalWidth > 0) and Table 1 holding at
# least one measured value. The page's inline script writes these counts into the DOM
# (`<body data-images-ok="N/M" data-table1-values="K">`); `--dump-dom` prints the DOM after the
# page's load event within the virtual-time budget. A screenshot of the page (1400 x 4000) is kept
# at SCREENSHOT whether the check passes or not.
#
# usage: ci/check-report.sh PAGE.html SCREENSHOT.png
set -euo pipefail
page=${1:?usage: ci/check-report.sh PAGE.html SCREENSHOT.png}
shot=${2:?usage: ci/check-report.sh PAGE.html SCREENSHOT.png}
chromium=${CHROMIUM:-chromium}
command -v "$chromium" >/dev/null 2>&1 || { echo "check-report: $chromium not found (Debian package chromium; .ci/run installs it)" >&2; exit 1; }
[ -f "$page" ] || { echo "check-report: no page $page (run replicate report first)" >&2; exit 1; }
url="file://$(cd "$(dirname "$page")" && pwd)/$(basename "$page")"
profile_dir=$(mktemp -d)
trap 'rm -rf "$profile_dir"' EXIT
# Runs as root in CI, hence --no-sandbox; no network, no first-run or update traffic.
flags=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run
  --disable-background-networking --disable-component-update --disable-sync
  --user-data-dir="$profile_dir")
dom=$("$chromium" "${flags[@]}" --virtual-time-budget=5000 --dump-dom "$url" 2>/dev/null) || {
  echo "check-report: chromium failed on $url" >&2
  exit 1
}
# The screenshot first, so that a failing page leaves one to look at.
mkdir -p "$(dirname "$shot")"
rm -f "$shot"
"$chromium" "${flags[@]}" --virtual-time-budget=5000 --window-size=1400,4000 \
  --screenshot="$shot" "$url" >/dev/null 2>&1 || true
[ -s "$shot" ] || { echo "check-report: chromium wrote no screenshot $shot" >&2; exit 1; }
images=$(grep -o 'data-images-ok="[0-9]*/[0-9]*"' <<<"$dom" | head -1 | sed 's/.*="\(.*\)"/\1/') || true
values=$(grep -o 'data-table1-values="[0-9]*"' <<<"$dom" | head -1 | sed 's/.*="\(.*\)"/\1/') || true
if [ -z "$images" ] || [ -z "$values" ]; then
  echo "check-report: $page: empty page (its script wrote no image or Table 1 count into the DOM)" >&2
  exit 1
fi
loaded=${images%/*}
total=${images#*/}
if [ "$total" -lt 1 ]; then
  echo "check-report: $page: no image on the page" >&2
  exit 1
fi
if [ "$loaded" != "$total" ]; then
  echo "check-report: $page: only $loaded of $total images loaded (a broken image)" >&2
  exit 1
fi
if [ "$values" -lt 1 ]; then
  echo "check-report: $page: Table 1 holds no measured value" >&2
  exit 1
fi
echo "check-report: $page: $loaded/$total images loaded, $values Table 1 values; screenshot $shot"
