"""U1's pre-registered reading (studies/u1-umap-seeds.md) from probe umap's metrics.json."""
import json, sys

from probe import umap_seeds

m = json.load(open(sys.argv[1]))
S, P = m["summary"]["dataset"], m["paired"]["dataset"]
print("seeds", m["seeds"])
for meth in S:
    e = S[meth]
    print(f"{meth:20s} kmeans_ari {e['kmeans_ari']['mean']:.3f} ± {e['kmeans_ari']['sd'] or 0:.3f} per seed "
          f"{ {k: round(v, 3) for k, v in e['kmeans_ari']['per_seed'].items()} }  hdbscan_ari {e['hdbscan_ari']['mean']:.3f}"
          f"  kmeans_nmi {e['kmeans_nmi']['mean']:.3f}")
for meth in umap_seeds.ABLATIONS + ("random",):
    d = P[meth]["kmeans_ari"]
    print(f"carl - {meth:20s} {d['mean']:+.3f} CI {[round(x, 3) for x in d['ci95']]} diffs "
          f"{ {k: round(v, 3) for k, v in d['diffs'].items()} } -> {d['verdict']}")
v = umap_seeds.study_verdict(S, P, "carl")  # the rule lives in the library; `probe umap` prints it too
print("CARL beats:", v["reference_better_than"], "| ablation beats CARL:", v["better_than_reference"],
      "| CARL hdbscan above every ablation:", v["hdbscan_ari_above_every_ablation"], "| verdict:", v["verdict"].upper())
