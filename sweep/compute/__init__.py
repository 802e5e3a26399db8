"""The compute layer: rows grouped into compiled programs and chunks, the one batched path
(jit(vmap(evaluate))), the runner that turns its outputs into rows, the devices. Every file here is in the
engine's code fingerprint (sweep/store/provenance.py): it can change a value in a row."""
