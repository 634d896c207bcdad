#!/usr/bin/env bash
# Formats the C++ sources with .clang-format (Google-based, 110 columns).
#   scripts/format.sh            rewrite every tracked .cpp/.h in place
#   scripts/format.sh --check    list the files that differ; exit 1 if any do
#   scripts/format.sh FILE...    format only these files
set -euo pipefail
cd "$(dirname "$0")/.."
CLANG_FORMAT=${CLANG_FORMAT:-$(command -v clang-format || command -v clang-format-14 || true)}
if [ -z "$CLANG_FORMAT" ]; then
  echo "format.sh: clang-format not found (apt-get install clang-format)" >&2
  exit 2
fi
check=0
if [ "${1:-}" = "--check" ]; then check=1; shift; fi
if [ $# -gt 0 ]; then files=("$@"); else mapfile -t files < <(git ls-files '*.cpp' '*.h'); fi
if [ $check -eq 0 ]; then
  "$CLANG_FORMAT" -i --style=file "${files[@]}"
  exit 0
fi
differ=0
for f in "${files[@]}"; do
  if ! "$CLANG_FORMAT" --style=file "$f" | cmp -s - "$f"; then echo "$f"; differ=1; fi
done
exit $differ
