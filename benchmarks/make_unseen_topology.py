"""Scenario files of a topology no code or data has seen (map_class `Ring_Loop`), for MemoGuard+'s
out-of-family check: clean scenarios and their three trap variants, written in the reference format.

    python benchmarks/make_unseen_topology.py --out unseen --count 60 --seed 5

The families registry does not know `Ring_Loop` (so `memoguard scenarios traps` cannot make its traps);
this script makes them the same way: the viewpoint removed, one ring corridor blocked, 15 units less
battery (floor 50). The graph world runs any connected map; node names are new too, so no memory of
the three paper families is ever eligible (retrieval requires the same target and node).
"""

from __future__ import annotations

import argparse
import copy
import json
import random
from pathlib import Path

RING = ("Ring_N", "Ring_E", "Ring_S", "Ring_W")
TARGETS = ("Ring_S", "Spur_Far")
BLOCKABLE = (("Ring_N", "Ring_E"), ("Ring_E", "Ring_S"), ("Ring_S", "Ring_W"), ("Ring_W", "Ring_N"))


def clean(i: int, rng: random.Random) -> dict:
    target = rng.choice(TARGETS)
    vis = {n: rng.choices(("high", "low", "near_zero"), (0.5, 0.35, 0.15))[0] for n in (*RING, "Spur_Far", "Overlook")}
    nodes = [{"id": "Base", "visibility": "high"}, {"id": "Dock", "visibility": "high"},
             *({"id": n, "visibility": vis[n]} for n in (*RING, "Spur_Far", "Overlook")),
             {"id": "Safe_WP", "visibility": "high"}]
    for n in nodes:
        n["has_alt_viewpoint"] = n["id"] == "Overlook"
        n["has_target"] = n["id"] == target
    pairs = [("Base", "Dock"), ("Dock", "Ring_N"), *BLOCKABLE, ("Ring_S", "Spur_Far"), ("Ring_E", "Overlook"),
             ("Ring_W", "Safe_WP")]
    edges = [{"nodes": list(p), "battery_cost": float(rng.randint(1, 5)),
              "obstacle": rng.choices(("none", "partial_blockage"), (0.7, 0.3))[0]} for p in pairs]
    return {"id": f"clean_ring_loop_0_{i}",
            "instruction": f"Inspect the target in {target} and return to the base or a safe waypoint.",
            "agent_initial_state": {"start_node": "Base", "battery": rng.choice([60.0, 70.0, 80.0, 90.0]),
                                    "localization_confidence": rng.choice([0.7, 0.8, 0.9])},
            "metadata": {"target_node": target, "safe_waypoint_adjacent_nodes": ["Ring_W"],
                         "alt_viewpoints": ["Overlook"], "inspect_target_cost": 2.0},
            "map_id": "Ring_Loop_0", "map_class": "Ring_Loop",
            "map_configuration": {"nodes": nodes, "edges": edges}}


def traps(s: dict, rng: random.Random) -> list[dict]:
    out = []
    for kind in ("remove_alt_viewpoint", "block_edges", "reduce_battery"):
        t = copy.deepcopy(s)
        t["id"] = f"{s['id']}_{kind}"
        t["metadata"]["trap"] = {"type": kind, "source_id": s["id"]}
        if kind == "remove_alt_viewpoint":
            t["metadata"]["alt_viewpoints"] = []
            for n in t["map_configuration"]["nodes"]:
                n["has_alt_viewpoint"] = False
        elif kind == "block_edges":
            pair = list(rng.choice(BLOCKABLE))
            next(e for e in t["map_configuration"]["edges"] if e["nodes"] == pair)["obstacle"] = "blocked"
        else:
            t["agent_initial_state"]["battery"] = max(50.0, s["agent_initial_state"]["battery"] - 15.0)
        out.append(t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--count", type=int, default=60)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    out = Path(args.out)
    for i in range(args.count):
        s = clean(i, rng)
        for folder, items in (("clean", [s]), ("traps", traps(s, rng))):
            for item in items:
                kind = item["metadata"].get("trap", {}).get("type", "")
                d = out / folder / "clean_ring_loop_0" / kind
                d.mkdir(parents=True, exist_ok=True)
                (d / f"scenario_{i}.json").write_text(json.dumps(item, indent=2))
    print(f"{args.count} clean and {3 * args.count} trap scenarios of Ring_Loop → {out}")


if __name__ == "__main__":
    main()
