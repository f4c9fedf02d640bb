"""A deterministic safetensors writer (numpy only).

``safetensors.numpy.save_file`` writes the ``__metadata__`` map in hash order, so two runs give different bytes.
This writer emits the header with sorted keys and the tensors in sorted name order; the file is a standard
safetensors file (read back with ``safetensors.numpy.load_file`` or the Rust ``safetensors`` crate).
"""

from __future__ import annotations

import json
import os
import struct

import numpy as np

DTYPES = {
    np.dtype(np.float32): "F32",
    np.dtype(np.float64): "F64",
    np.dtype(np.int32): "I32",
    np.dtype(np.int64): "I64",
    np.dtype(np.uint8): "U8",
}


def write(path: str, tensors: dict, metadata: dict | None = None) -> None:
    """Write ``tensors`` (name -> numpy array of a dtype in DTYPES) and string ``metadata`` to ``path``."""
    header = {}
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in sorted(metadata.items())}
    blobs, off = [], 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        if a.dtype not in DTYPES:
            raise ValueError(f"tensor {name}: dtype {a.dtype} not supported")
        raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": DTYPES[a.dtype], "shape": list(a.shape), "data_offsets": [off, off + len(raw)]}
        blobs.append(raw)
        off += len(raw)
    h = json.dumps(header, separators=(",", ":"), sort_keys=True).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)
