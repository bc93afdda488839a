"""U1's pre-registered reading (studies/u1-umap-seeds.md) from probe umap's metrics.json."""
import json, sys
m = json.load(open(sys.argv[1]))
S, P = m["summary"]["dataset"], m["paired"]["dataset"]
abl = ["single-action-carl", "multi-action-idm", "single-action-idm"]
print("seeds", m["seeds"])
for meth in S:
    e = S[meth]
    print(f"{meth:20s} kmeans_ari {e['kmeans_ari']['mean']:.3f} ± {e['kmeans_ari']['sd'] or 0:.3f} per seed "
          f"{ {k: round(v, 3) for k, v in e['kmeans_ari']['per_seed'].items()} }  hdbscan_ari {e['hdbscan_ari']['mean']:.3f}"
          f"  kmeans_nmi {e['kmeans_nmi']['mean']:.3f}")
verd = {}
for meth in abl + ["random"]:
    d = P[meth]["kmeans_ari"]
    verd[meth] = d["verdict"]
    print(f"carl - {meth:20s} {d['mean']:+.3f} CI {[round(x, 3) for x in d['ci95']]} diffs "
          f"{ {k: round(v, 3) for k, v in d['diffs'].items()} } -> {d['verdict']}")
beats = [a for a in abl if verd[a] == "reference better"]
worse = [a for a in abl if verd[a] == "other better"]
hd = all(S["carl"]["hdbscan_ari"]["mean"] > S[a]["hdbscan_ari"]["mean"] for a in abl)
if worse:
    v = "CONTRADICTED"
elif len(beats) == 3 and verd["random"] == "reference better" and hd:
    v = "SUPPORTED"
elif beats:
    v = "PARTLY SUPPORTED"
else:
    v = "NOT SUPPORTED"
print("CARL beats:", beats, "| ablation beats CARL:", worse, "| CARL hdbscan above every ablation:", hd, "| verdict:", v)
