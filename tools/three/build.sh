#!/usr/bin/env bash
# Re-make ccmc/view/assets/three.min.js and three-LICENSE from three.js on the npm registry.
#
# The versions are pinned in package.json and package-lock.json (with their integrity hashes),
# so `npm ci` fetches exactly those. esbuild bundles the names entry.js lists (what
# ccmc/view/assets/viewer.js uses) and the OrbitControls addon into one minified script that
# defines the global THREE: the page inlines it, so it needs no network and no module loader.
# three's npm package has no minified build of its own (0.187.0 ships build/three.module.js,
# 0.66 MB, and build/three.core.js, 1.47 MB, unminified).
#
#   bash tools/three/build.sh      (needs node and npm; writes only the two files above)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
assets="$here/../../ccmc/view/assets"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cp "$here/package.json" "$here/package-lock.json" "$here/entry.js" "$work/"
cd "$work"
echo "fetching three and esbuild from npm (versions pinned in package-lock.json)"
npm ci --no-audit --no-fund --ignore-scripts --loglevel=error
version="$(node -p "JSON.parse(require('fs').readFileSync('node_modules/three/package.json')).version")"
revision="${version#*.}"; revision="${revision%%.*}"
copyright="$(grep -m1 -i copyright node_modules/three/LICENSE)"
{
  echo "/*! three.js r$revision (npm three@$version), The MIT License, $copyright:"
  echo " * see three-LICENSE. The names ccmc's viewer uses and the OrbitControls addon, bundled and minified"
  echo " * by tools/three/build.sh (esbuild) as the global THREE. */"
  npx --no-install esbuild entry.js --bundle --minify --format=iife --global-name=THREE \
    --legal-comments=none --target=es2020 --log-level=warning
} > "$assets/three.min.js"
cp node_modules/three/LICENSE "$assets/three-LICENSE"
echo "wrote $assets/three.min.js ($(wc -c < "$assets/three.min.js") bytes) and $assets/three-LICENSE"
