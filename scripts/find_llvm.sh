#!/usr/bin/env bash
# Prints the path of a libLLVM >= 16 for Dr.Jit's CPU backend (LLVM 15 crashes, 14 is refused).
# Prefers 19, the version this project is tested with. Prints nothing and exits 1 if none exists.
set -u
for v in 19 20 18 17 16; do
  for f in /usr/lib/llvm-$v/lib/libLLVM.so /usr/lib/llvm-$v/lib/libLLVM-$v.so /usr/lib/*-linux-gnu/libLLVM.so.$v* /usr/lib/*-linux-gnu/libLLVM-$v.so*; do
    [ -e "$f" ] && { echo "$f"; exit 0; }
  done
done
exit 1
