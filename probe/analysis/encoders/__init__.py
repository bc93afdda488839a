"""Encoders: the one interface through which every analysis embeds (s, g) pairs.

An :class:`probe.analysis.encoders.base.Encoder` embeds float32 batches of states and goals
([N, obs_dim] each) to [N, d] float32 and carries its name, input and output widths and
provenance (kind, path, sha256). One module per source: a probe run directory
(:mod:`.run_dir`), the random encoder (:mod:`.random_init`), an ONNX file (:mod:`.onnx_file`), a
``torch.export`` program (:mod:`.pt2_file`) and an embeddings file (:mod:`.embeddings_file`);
:mod:`.load` turns ``--encoder NAME=PATH`` into one of them by the file's content. The inputs
that an analysis embeds, and the inputs files ``probe inputs`` writes, are :mod:`.inputs`;
``probe export`` is :mod:`.export`. The analyses (umap, neighbours) take encoders and never build
the models behind them.
"""
