#!/usr/bin/env bash
# Print the path of a working Python X.Y interpreter, or fail with a message that says how to get one.
#   scripts/find_python.sh 3.13
# Looks, in order, at: $PYTHON<X><Y> (e.g. PYTHON313=/opt/py/bin/python3.13), pythonX.Y on the PATH,
# pyenv's installed X.Y.* versions (newest first), /usr/bin, /usr/local/bin.
set -u
want="$1"
var="PYTHON${want/./}"
works() {  # the candidate runs and really is Python $want
  [ -n "$1" ] && "$1" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$want'.split('.'))))" \
    >/dev/null 2>&1
}
candidates=("${!var:-}" "$(command -v "python$want" 2>/dev/null)")
if command -v pyenv >/dev/null 2>&1; then
  for v in $(pyenv versions --bare 2>/dev/null | grep -E "^${want//./\\.}\.[0-9]+$" | sort -t. -k3 -n -r); do
    candidates+=("$(PYENV_VERSION="$v" pyenv which "python$want" 2>/dev/null)")
  done
fi
candidates+=("/usr/bin/python$want" "/usr/local/bin/python$want")
for c in "${candidates[@]}"; do
  if works "$c"; then
    # a pyenv shim only works with PYENV_VERSION set: resolve it to the real binary
    "$c" -c "import sys; print(sys.executable)"
    exit 0
  fi
done
echo "Python $want not found: install it (e.g. 'pyenv install $want') or set $var=/path/to/python$want" >&2
exit 1
