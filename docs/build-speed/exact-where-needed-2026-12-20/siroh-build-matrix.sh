#!/bin/bash
# exact where needed vs all-exact vs SIROH, binned, every bundled scene
export SIROH_SCENE_DIR=/work/shared/scenes
B=target/release/siroh
for sc in cornell-box room cornell sibenik sponza forest conference; do
  for v in siroh exact exact-all; do
    case $v in siroh) a="--heuristic siroh";; exact) a="--heuristic exact";; exact-all) a="--heuristic exact --exact-everywhere";; esac
    $B --threads 1 build $sc $a --no-measures --json /tmp/$sc-$v.json > /tmp/$sc-$v.txt 2>&1
    echo "$sc $v: $(grep -E 'built in' /tmp/$sc-$v.txt | sed 's/.*built in/built in/') | $(grep cost: /tmp/$sc-$v.txt) | $(grep 'exact metric' /tmp/$sc-$v.txt)"
  done
done
