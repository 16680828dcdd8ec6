#!/usr/bin/env bash
# Debian packages the tests need. Installs only what is missing.
#   libegl1 libegl-mesa0 libgl1-mesa-dri: MuJoCo's headless (EGL, Mesa software) rendering;
#   chromium: the headless browser that tests `ncsm report --html` (driven by playwright; docs/report.md),
#     without its recommends (they pull in systemd, CUPS, avahi and Perl, none of which a headless test uses).
set -euo pipefail
groups=("libegl1 libegl-mesa0 libgl1-mesa-dri" "chromium")
options=("" "--no-install-recommends")
apt=()
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  apt=(env DEBIAN_FRONTEND=noninteractive apt-get)
elif command -v sudo >/dev/null && command -v apt-get >/dev/null; then
  apt=(sudo DEBIAN_FRONTEND=noninteractive apt-get)
fi
updated=0
for i in "${!groups[@]}"; do
  missing=()
  for p in ${groups[$i]}; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  [ ${#missing[@]} -eq 0 ] && continue
  if [ ${#apt[@]} -eq 0 ]; then
    echo "install_system_deps: please install ${missing[*]} (MuJoCo's offscreen rendering; the HTML report's browser test)" >&2
    exit 1
  fi
  [ $updated -eq 1 ] || { "${apt[@]}" update -qq; updated=1; }
  # shellcheck disable=SC2086  # options[i] is empty or one flag
  "${apt[@]}" install -y -qq ${options[$i]} "${missing[@]}"
done
