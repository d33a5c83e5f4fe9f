#!/usr/bin/env python3
"""Pairs a fine-tuned model, its base model and PIBT on a shared set with
LaCAM3's first solution, instance by instance.

usage: compare-finetune.py PEER_TSV SET NAME=EVAL_CSV [NAME=EVAL_CSV ...]

Sums of costs are also given as a ratio to the run named `pibt`. Per agent
count: runs that got every robot home (each configuration, and LaCAM3), mean
sum of costs and makespan over the instances every configuration and LaCAM3
solved, the ratio to PIBT's sum of costs, LaCAM3's figures and the lower
bound (sum of shortest-path lengths) on those instances.
"""
import csv
import sys
from collections import defaultdict


def mean(xs):
    return sum(xs) / len(xs) if xs else float("nan")


def main():
    peer_path, set_name = sys.argv[1], sys.argv[2]
    peer = {}
    with open(peer_path) as f:
        for r in csv.DictReader(f, delimiter="\t"):
            if r["mode"] == "first" and r["set"] == set_name:
                peer[(int(r["agents"]), r["case"])] = r
    runs = {}
    for arg in sys.argv[3:]:
        name, path = arg.split("=", 1)
        with open(path) as f:
            runs[name] = {(int(r["agents"]), r["instance"]): r for r in csv.DictReader(f)}
    names = list(runs)
    counts = sorted({k for rs in runs.values() for (k, _) in rs})
    print(f"| agents | instances | all solved | " + " | ".join(f"{n}: home / SoC / SoC÷pibt / makespan" for n in names)
          + " | LaCAM3 first: home / SoC / makespan | lower bound |")
    print("|---" * (5 + len(names)) + "|")
    for k in counts:
        keys = sorted(key for key in runs[names[0]] if key[0] == k)
        home = {n: sum(runs[n].get(key, {}).get("all_arrived") == "true" for key in keys) for n in names}
        peer_home = sum(peer.get(key, {}).get("solved") == "1" for key in keys)
        common = [key for key in keys
                  if all(runs[n].get(key, {}).get("all_arrived") == "true" for n in names)
                  and peer.get(key, {}).get("solved") == "1"]
        soc = {n: mean([float(runs[n][key]["sum_of_costs"]) for key in common]) for n in names}
        mk = {n: mean([float(runs[n][key]["makespan"]) for key in common]) for n in names}
        pibt = soc.get("pibt", float("nan"))
        cells = [f"{home[n]} / {soc[n]:,.0f} / {soc[n] / pibt:.3f} / {mk[n]:.1f}" for n in names]
        lacam_soc = mean([float(peer[key]["soc"]) for key in common])
        lacam_mk = mean([float(peer[key]["makespan"]) for key in common])
        lb = mean([float(peer[key]["soc_lb"]) for key in common])
        print(f"| {k} | {len(keys)} | {len(common)} | " + " | ".join(cells)
              + f" | {peer_home} / {lacam_soc:,.0f} / {lacam_mk:.1f} | {lb:,.0f} |")


if __name__ == "__main__":
    main()
