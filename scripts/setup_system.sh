#!/usr/bin/env bash
# System packages the project needs, installed only when missing (idempotent):
#  - libllvm19: Dr.Jit's CPU (LLVM) backend needs LLVM >= 16 (15 crashes at the first kernel, 14 is refused);
#  - chromium-headless-shell: the browser the report tests drive through Playwright.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
need=()
bash "$here/find_llvm.sh" >/dev/null || need+=(libllvm19)
[ -x /usr/bin/chromium-headless-shell ] || need+=(chromium-headless-shell)   # the path tests/test_report.py drives
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" != 0 ]; then SUDO=sudo; else SUDO=; fi
  echo "setup: installing Debian packages: ${need[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
fi
bash "$here/find_llvm.sh" >/dev/null || { echo "setup: no libLLVM >= 16 found after install" >&2; exit 1; }
