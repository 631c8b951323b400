#!/usr/bin/env bash
# Install what the headless tests need beyond Python, when missing and possible:
#  - libegl1 libegl-mesa0 libgl1-mesa-dri: Blender's headless GPU context (EGL on Mesa llvmpipe)
#  - the Khronos glTF validator (npm package gltf-validator) into build/node
set -u
cd "$(dirname "$0")/.."
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing ${need[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "note: ${need[*]} missing (need root + apt-get); GPU picking tests will report it" >&2
  fi
fi
if [ ! -f build/node/node_modules/gltf-validator/package.json ]; then
  if command -v npm >/dev/null; then
    echo "installing gltf-validator into build/node"
    npm install --silent --no-audit --no-fund --prefix build/node gltf-validator@2.0.0-dev.3.10 >/dev/null 2>&1 \
      || echo "note: could not install gltf-validator; the glTF validation test will report it" >&2
  else
    echo "note: npm missing; the glTF validation test will report it" >&2
  fi
fi
exit 0
