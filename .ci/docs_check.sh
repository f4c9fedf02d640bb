#!/usr/bin/env bash
# Docs hygiene, no build (about a second): fails on
#  1. machine-local absolute paths (/work/, /root/, /home/, /Users/) anywhere in docs/*.md, README.md and
#     tools/reference/*.md, and in code comments (`//`) under src/ and tools/src/; /tmp/ is allowed in docs
#     (obviously temporary scratch paths in example commands) but not in code comments;
#  2. dated history headings in docs: a Markdown heading or a bold lead-in (`**...**` at the start of a line),
#     outside code blocks, that names a work period ("Session 3", "session 3") or a date ("2026-12-13").
# The engine sizes quoted in README.md, docs/ENGINE.md and docs/EMBEDDED.md are checked against `size_of` by
# `cargo test -p tpcn-tools --test docs_sizes`.
set -uo pipefail
cd "$(dirname "$0")/.."

fail=0
docs=(docs/*.md README.md tools/reference/*.md)
# text data shipped beside the docs (measurement records such as docs/img/scaling.json)
data=(docs/img/*.json)

# 1a. docs: any occurrence, code blocks included.
if grep -nE '(/work/|/root/|/home/|/Users/)' "${docs[@]}"; then
  echo "docs_check: machine-local absolute path in the docs above; use a repository-relative path or a placeholder such as \$DATA" >&2
  fail=1
fi

# 1a'. the docs' data files: the same rule, /tmp/ included (a recorded path is no example command).
if grep -nE '(/work/|/root/|/home/|/Users/|/tmp/)' "${data[@]}"; then
  echo "docs_check: machine-local absolute path in a data file under docs/ above; record placeholders (\$DATA)" >&2
  fail=1
fi

# 1b. code comments: the text after `//` on a line.
if grep -rnE --include='*.rs' '//.*(/work/|/root/|/home/|/Users/|/tmp/)' src tools/src; then
  echo "docs_check: machine-local absolute path in a code comment above" >&2
  fail=1
fi

# 2. dated history headings, outside fenced code blocks.
heads=$(awk '
  /^[[:space:]]*```/ { fence = !fence; next }
  fence { next }
  /^#+[[:space:]]/ || /^\*\*/ {
    line = $0
    if (match(line, /^\*\*[^*]*\*\*/)) line = substr(line, RSTART, RLENGTH)
    if (line ~ /[Ss]ession [0-9]/ || line ~ /(^|[^0-9])20[0-9][0-9]-[0-9][0-9]/) print FILENAME ":" FNR ": " $0
  }' "${docs[@]}")
if [ -n "$heads" ]; then
  printf '%s\n' "$heads"
  echo "docs_check: dated history heading above; docs state what is true now, history goes to CHANGELOG.md" >&2
  fail=1
fi

if [ "$fail" -eq 0 ]; then echo "docs_check: ok"; fi
exit "$fail"
