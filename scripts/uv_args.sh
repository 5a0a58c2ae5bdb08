# shellcheck shell=bash
# Sourced by setup.sh (and its test): needs $VPY, the venv's python.
# uv installs the same wheels ~3x faster than pip (measured here from empty caches, both
# under the same load: 104 s against 357 s wall, 45 s against 123 s CPU). It does not read
# pip's configuration, so uv_args mirrors pip's indexes, find-links, constraints and CA
# bundle (`pip config list`, which includes PIP_* variables) and keeps pip's rule that every
# index is searched for the best version. LOGSCAN_INSTALLER=pip keeps pip for everything.
uv_args() {
  local line key val item seen=" "
  UVA=(--python "$VPY" --index-strategy unsafe-best-match)
  while IFS= read -r line; do
    key=${line%%=*}; key=${key##*.}; val=${line#*=}; val=${val#\'}; val=${val%\'}
    for item in $val; do
      case " $key " in
        " index-url "|" extra-index-url "|" find-links "|" constraint ") ;;
        " cert ") export SSL_CERT_FILE="$item"; continue ;;
        *) continue ;;
      esac
      case "$seen" in *" $key=$item "*) continue ;; esac
      seen="$seen$key=$item "
      case $key in
        index-url) UVA+=(--index-url "$item") ;;
        extra-index-url) UVA+=(--extra-index-url "$item") ;;
        find-links) UVA+=(--find-links "$item") ;;
        constraint) UVA+=(--constraint "$item") ;;
      esac
    done
  done < <("$VPY" -m pip config list 2>/dev/null)
}
