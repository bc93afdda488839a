"""The pointmaze generator writes the committed bytes on this machine (a small dataset, the real env and files).

Every study keys its trials by the dataset's sha256 and never mixes datasets. A machine whose generator writes other
bytes would train on other data without a word, so this test fails there instead, naming what differs: the files, the
arrays in them, and the generator version.
"""

import hashlib
import json

import numpy as np

from probe.core import io as pio
from probe.data.generate import pointmaze, run_generator

NAME = "pointmaze-medium-navigate-v0"
SMALL = dict(seed=0, episodes=10, episode_steps=500)  # 10 train + 1 val episodes of 500 steps: a few seconds
GENERATOR_VERSION = 2  # the version that made the constants below
# Made on an AMD EPYC, 2 cores (lscpu: model name "AMD EPYC", family 26 model 2), AVX-512 present (avx512f, avx512bw,
# avx512dq, avx512vl, avx512_vnni, avx512_bf16, ...), numpy 2.4.6, mujoco 4.0.1, glibc 2.36. The same bytes there
# under OPENBLAS_CORETYPE=Haswell with NPY_DISABLE_CPU_FEATURES=X86_V4 (numpy's AVX-512 loops off); not checked on
# another CPU.
FILES = {  # file name -> sha256 of its bytes
    f"{NAME}.npz": "8c48fba3c567474a65fd6648d3343b527c2401509c84c3338aa0913324abac7d",
    f"{NAME}-val.npz": "5edf9c8de80ca9c79ea6f1360e86f992c0cf14f7ef4cfc8e113eb7310b87db65",
}
MEMBERS = {  # file name -> {array: "dtype shape sha256 of its C-order bytes"}
    f"{NAME}.npz": {
        "actions": "<f4 5000x2 756a535de3f3729a4dd8e25221fc8843436f399ece5611aa008f344fd469eb3b",
        "observations": "<f4 5000x2 771e55ceb3a9e9a48d2cdedaf5334e6fabd73286dec90135a28d5ecd6e0d8aec",
        "qpos": "<f4 5000x2 771e55ceb3a9e9a48d2cdedaf5334e6fabd73286dec90135a28d5ecd6e0d8aec",
        "qvel": "<f4 5000x2 474a9b8822d1fabcab5ab75c42fe3ff7c58720735547fa1d7514e907fa2fa804",
        "terminals": "|b1 5000 3676471b99743e86d081f8753af3051dc87298d05999fe47a7f0a29cc1956eb4",
    },
    f"{NAME}-val.npz": {
        "actions": "<f4 500x2 5f9e6ee95fbff4858e97736c8570ccde5f0342bdb277a94b3c604a642df1f48e",
        "observations": "<f4 500x2 77d11b36e28b7da7d3927ca5b2f7bcb2f54c7a0e9690dc07a267dd7e745100eb",
        "qpos": "<f4 500x2 77d11b36e28b7da7d3927ca5b2f7bcb2f54c7a0e9690dc07a267dd7e745100eb",
        "qvel": "<f4 500x2 bca43808055fce1de4fb2022734d33ae67910fa6d2d1befcd05f430858fcea4a",
        "terminals": "|b1 500 6aa8bde63b416a06148a3b4cbee00e53d427ab287f3fade337124693bca4d216",
    },
}


def member_digest(array: np.ndarray) -> str:
    """``"<dtype> <shape> <sha256>"`` of an array's C-order bytes."""
    shape = "x".join(map(str, array.shape))
    return f"{array.dtype.str} {shape} {hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()}"


def digests(paths) -> tuple[dict, dict]:
    """({file name: sha256}, {file name: {array: member_digest}}) of the generated train and val files."""
    files, members = {}, {}
    for path in paths:
        files[path.name] = pio.sha256_file(path)
        with np.load(path, allow_pickle=False) as z:
            members[path.name] = {k: member_digest(z[k]) for k in sorted(z.files)}
    return files, members


def what_differs(files: dict, members: dict, version) -> str:
    """One paragraph: which files and arrays differ from the committed constants, and where to look."""
    lines = []
    if version != GENERATOR_VERSION:
        lines.append(f"the generator is version {version}, the constants are version {GENERATOR_VERSION}'s")
    for name, want in FILES.items():
        if files.get(name) == want:
            continue
        lines.append(f"{name}: sha256 {files.get(name)}, expected {want}")
        have, expected = members.get(name, {}), MEMBERS.get(name, {})
        changed = [k for k in sorted(set(have) | set(expected)) if have.get(k) != expected.get(k)]
        for k in changed:
            lines.append(f"  array {k!r}: {have.get(k, 'absent')}, expected {expected.get(k, 'absent')}")
        if not changed:
            lines.append("  every array is the same: the npz container differs (numpy's zip writer or zlib)")
    return ("\n".join(lines) + "\nIf the generator was changed on purpose, raise GENERATOR_VERSION in "
            "probe/data/generate/pointmaze.py and record the new bytes here (the studies keyed to the old dataset "
            "cannot be resumed on the new one). If not, this machine generates other data than the one that made "
            "the constants: its studies would train on other data (studies/README.md, 'Machines and datasets').")


def test_a_small_pointmaze_dataset_has_the_committed_bytes(tmp_path):
    paths = run_generator(NAME, tmp_path, workers=1, progress=False, **SMALL)
    meta = json.loads(paths[2].read_text())
    files, members = digests(paths[:2])
    version = meta.get("generator_version")
    assert (files, version) == (FILES, GENERATOR_VERSION), what_differs(files, members, version)
    assert version == pointmaze.GENERATOR_VERSION
    assert members == MEMBERS


def test_the_message_names_the_arrays_that_differ():
    files = dict(FILES, **{f"{NAME}.npz": "0" * 64})
    members = {name: dict(arrays) for name, arrays in MEMBERS.items()}
    members[f"{NAME}.npz"]["actions"] = "<f4 5000x2 " + "1" * 64
    text = what_differs(files, members, GENERATOR_VERSION)
    assert f"{NAME}.npz: sha256 {'0' * 64}" in text and "array 'actions'" in text
    assert "array 'observations'" not in text and f"{NAME}-val.npz" not in text
    assert "GENERATOR_VERSION in probe/data/generate/pointmaze.py" in text
    assert "the npz container differs" in what_differs(files, MEMBERS, GENERATOR_VERSION)
    assert "version 1, the constants are version 2's" in what_differs(FILES, MEMBERS, 1)
