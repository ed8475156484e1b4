#!/usr/bin/env bash
# `make wheel-check`: the wheel of dist/ installed where no Rust is, and run.
#
# A fresh virtual environment outside the repository, a PATH from which every folder
# holding cargo or rustc (and ~/.cargo/bin) is left out, the wheel installed by pip
# with its dependencies from the package index (wheels only: nothing is compiled), then
# `sandlash reproduce paper-sim` from a folder outside the repository, its output
# checked against the committed docs/figures/paper-sim/table.csv (the same numbers).
# The wheel's tags (abi3, manylinux2014 = manylinux_2_17) are read from its WHEEL file
# and auditwheel says which manylinux policy its shared library meets.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)

fail() { echo "wheel-check: $*" >&2; exit 1; }

shopt -s nullglob
wheels=(dist/sandlash-*.whl)
[ ${#wheels[@]} -eq 1 ] || fail "expected one wheel in dist/, found ${#wheels[@]} (run make wheel)"
wheel="$repo/${wheels[0]}"
python=$(command -v "${PYTHON:-python3}") || fail "no ${PYTHON:-python3} on PATH"

# PATH without Rust
norust=""
IFS=: read -ra dirs <<< "$PATH"
for d in "${dirs[@]}"; do
    [ -n "$d" ] || continue
    case "$d" in "$HOME/.cargo"* | *"/.rustup"*) continue ;; esac
    if [ -e "$d/cargo" ] || [ -e "$d/rustc" ]; then continue; fi
    norust="${norust:+$norust:}$d"
done

tmp=$(mktemp -d "${TMPDIR:-/tmp}/sandlash-wheel-check.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
cd "$tmp"
norust_env() { env -u CARGO_HOME -u RUSTUP_HOME -u VIRTUAL_ENV -u PYTHONPATH PATH="$tmp/venv/bin:$norust" "$@"; }

echo "wheel-check: $(basename "$wheel")"
"$python" -m venv "$tmp/venv"
norust_env bash -c '! command -v cargo && ! command -v rustc' >/dev/null \
    || fail "cargo or rustc is still on the PATH of the check"
norust_env python -m pip install --quiet --upgrade pip
norust_env python -m pip install --quiet --only-binary=:all: "$wheel" auditwheel

# the tags, from the wheel's own metadata
norust_env python - "$wheel" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    name = next(n for n in z.namelist() if n.endswith(".dist-info/WHEEL"))
    tags = [line.split(":", 1)[1].strip() for line in z.read(name).decode().splitlines() if line.startswith("Tag:")]
    libs = [n for n in z.namelist() if n.endswith(".so")]
ok = {"cp310-abi3-manylinux2014_x86_64", "cp310-abi3-manylinux_2_17_x86_64"}
if not ok & set(tags):
    sys.exit(f"wheel-check: {name}: tags {tags}, expected one of {sorted(ok)}")
if libs != ["sandlash/_core.abi3.so"]:
    sys.exit(f"wheel-check: the wheel's shared libraries are {libs}, expected sandlash/_core.abi3.so")
print("wheel-check: tags " + ", ".join(tags))
PY
norust_env auditwheel show "$wheel" > auditwheel.txt || fail "auditwheel show failed: $(cat auditwheel.txt)"
grep -q 'consistent with the following platform tag: "manylinux_2_17_x86_64"' <(tr -s ' \n' ' ' < auditwheel.txt) \
    || fail "auditwheel does not find the wheel consistent with manylinux_2_17_x86_64: $(cat auditwheel.txt)"
echo "wheel-check: auditwheel: consistent with manylinux_2_17_x86_64 (manylinux2014)"

# the package comes from the virtual environment, not from the repository
where=$(norust_env python -c "import sandlash, sandlash._core as c; print(c.__file__)")
case "$where" in "$tmp/venv/"*) ;; *) fail "sandlash._core imported from $where, not from the fresh environment" ;; esac

norust_env sandlash reproduce paper-sim --out "$tmp/out/paper-sim" --runs 50 --seed 0
for f in fig03_clean_states fig04_actual_states fig05_mkf_estimates fig06_mkf_errors fig07_kf_estimates \
         fig08_kf_errors figs_skf_estimates figs_skf_errors fig09_mse figs_mse_clean; do
    png="$tmp/out/paper-sim/$f.png"
    [ -s "$png" ] || fail "$png: missing or empty"
    [ "$(head -c 8 "$png" | od -An -tx1 | tr -d ' \n')" = "89504e470d0a1a0a" ] || fail "$png: not a PNG"
done
[ -s "$tmp/out/paper-sim/table.md" ] || fail "table.md missing"
cmp "$tmp/out/paper-sim/table.csv" "$repo/docs/figures/paper-sim/table.csv" \
    || fail "table.csv differs from docs/figures/paper-sim/table.csv"
echo "wheel-check: sandlash reproduce paper-sim from the wheel, without Rust: 10 figures, table.csv as committed"
