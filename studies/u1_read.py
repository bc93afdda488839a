"""U1's pre-registered reading (studies/u1-umap-seeds.md) from probe umap's metrics.json.

    python studies/u1_read.py METRICS.json [REFERENCE]    (REFERENCE: carl, carl-b1024 or hiql+carl; default carl)
"""
import json, sys

from probe.analysis.umap import seeds as umap_seeds

m = json.load(open(sys.argv[1]))
ref = sys.argv[2] if len(sys.argv) > 2 else "carl"
S, P = m["summary"]["dataset"], m["paired"]["dataset"]
print("seeds", m["seeds"])
for meth in S:
    e = S[meth]
    print(f"{meth:20s} kmeans_ari {e['kmeans_ari']['mean']:.3f} ± {e['kmeans_ari']['sd'] or 0:.3f} per seed "
          f"{ {k: round(v, 3) for k, v in e['kmeans_ari']['per_seed'].items()} }  hdbscan_ari {e['hdbscan_ari']['mean']:.3f}"
          f"  kmeans_nmi {e['kmeans_nmi']['mean']:.3f}")
ablations = umap_seeds.ablations_of(ref)
for meth in [a for a in ablations if a in P] + [x for x in P if x not in ablations]:
    d = P[meth]["kmeans_ari"]
    print(f"{ref} - {meth:20s} {d['mean']:+.3f} CI {[round(x, 3) for x in d['ci95']]} diffs "
          f"{ {k: round(v, 3) for k, v in d['diffs'].items()} } -> {d['verdict']}")
v = umap_seeds.study_verdict(S, P, ref)  # the rule lives in the library; `probe umap` prints it too
if v is None:
    sys.exit(f"no verdict: {ref} or one of {ablations} is missing, or too few seeds")
print(f"{ref} beats:", v["reference_better_than"], "| ablation beats CARL:", v["better_than_reference"],
      f"| {ref} hdbscan above every ablation:", v["hdbscan_ari_above_every_ablation"], "| verdict:", v["verdict"].upper())
