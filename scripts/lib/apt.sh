# Sourced by the project's scripts: install Debian packages that are missing.
#
#   apt_install WHO WHY PKG...   e.g. apt_install qemu-check "for the QEMU check" qemu-system-arm
#
# Nothing to do without packages. Uses sudo unless run as root; refuses
# (exit 2) where there is no apt-get, naming what to install by hand. The
# package lists are updated once per call, the install is quiet and
# non-interactive; a failure of either ends the calling script (set -e).
apt_install() {
  local who=$1 why=$2
  shift 2
  (($#)) || return 0
  echo "$who: installing $* ($why)" >&2
  if ! command -v apt-get >/dev/null; then
    echo "$who: apt-get not found (not Debian/Ubuntu); install $* by hand" >&2
    exit 2
  fi
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}
