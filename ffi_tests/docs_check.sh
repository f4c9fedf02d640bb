#!/usr/bin/env bash
# The "fresh folder" check of docs/C_API.md: installs the CMake package with the documented commands, copies the
# documented CMakeLists.txt and C++ program verbatim into an empty folder, builds them with find_package and with
# pkg-config, and runs both on a model blob; also compiles the documented C snippet. Needs cmake, pkg-config, c++.
# Usage: ffi_tests/docs_check.sh [WORK_DIR]   (run from the repository root; CI runs it after cargo test)
set -euo pipefail
root="$(pwd)"
work="${1:-$(mktemp -d)}"
rm -rf "$work" && mkdir -p "$work/app"

# the documented extraction: fenced blocks of docs/C_API.md
python3 - "$root/docs/C_API.md" "$work/app" <<'PY'
import re, sys
doc, out = sys.argv[1], sys.argv[2]
blocks = re.findall(r"```(\w+)\n(.*?)```", open(doc).read(), re.S)
pick = lambda lang, key: next(b for l, b in blocks if l == lang and key in b)
open(f"{out}/CMakeLists.txt", "w").write(pick("cmake", "find_package"))
open(f"{out}/app.cpp", "w").write(pick("cpp", "int main"))
open(f"{out}/forecast.c", "w").write(pick("c", "forecast("))
PY

# install (docs: "Install once"); TPCN_CARGO_TARGET_DIR reuses the workspace's release build
cmake -S . -B "$work/build-tpcn" -DCMAKE_BUILD_TYPE=Release -DTPCN_CARGO_TARGET_DIR="$root/target" >/dev/null
cmake --build "$work/build-tpcn" >/dev/null
cmake --install "$work/build-tpcn" --prefix "$work/prefix" >/dev/null
# TPCN_TOOLS: a tpcn-tools binary already built (CI: the one `cargo test --workspace` built); else `cargo run`
if [ -n "${TPCN_TOOLS:-}" ]; then tools=("$TPCN_TOOLS"); else tools=(cargo run -q -p tpcn-tools --); fi
"${tools[@]}" convert --weights models/synthetic.safetensors --out "$work/model.tpcn" --precision f32

cd "$work/app"
cmake -S . -B build -DCMAKE_PREFIX_PATH="$work/prefix" >/dev/null
cmake --build build >/dev/null
./build/app "$work/model.tpcn" | tee out_cmake.txt
export PKG_CONFIG_PATH="$work/prefix/lib/pkgconfig"
c++ -std=c++17 app.cpp $(pkg-config --cflags --libs tpcn) -o app
./app "$work/model.tpcn" | tee out_pkgconfig.txt
cmp out_cmake.txt out_pkgconfig.txt
grep -q "target 42 -> (" out_cmake.txt
cc -std=c11 -Wall -Wextra -Werror -pedantic $(pkg-config --cflags tpcn) -c forecast.c -o forecast.o
echo "docs_check: 3 passed, 0 failed"
