#!/bin/sh
# Fills fuzz/libfuzzer/corpus/<target>/ with mate-fuzz's seeds, named as the libFuzzer targets
# are; the `compact` target's inputs get the encoding's index (in `mate-fuzz --list` order) as
# first byte. Run from the workspace root.
set -e
seeds=$(mktemp -d)
cargo run --release -q -p mate-fuzz -- --write-seeds "$seeds"
for t in observation query reply dense-reply plan control scenario gt-json; do
  dir=fuzz/libfuzzer/corpus/$(echo "$t" | tr - _)
  mkdir -p "$dir"
  cp "$seeds/$t"/* "$dir/"
done
mkdir -p fuzz/libfuzzer/corpus/compact
i=0
for t in $(cargo run --release -q -p mate-fuzz -- --list | grep '^compact-'); do
  for s in "$seeds/$t"/*; do
    { printf "\\$(printf %03o "$i")"; cat "$s"; } > "fuzz/libfuzzer/corpus/compact/$t-$(basename "$s")"
  done
  i=$((i + 1))
done
rm -r "$seeds"
