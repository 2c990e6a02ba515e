#!/usr/bin/env python3
"""Writes tests/data/scenes/variants.gltf: a unit cube in grey whose
KHR_materials_variants `red` and `blue` give it a red or a blue base
colour (the test of settings.variant and `render --variant`). Standard
library only; the output is committed."""
import base64, json, pathlib, struct

faces = [  # normal, two tangent axes
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)), ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    ((0, 1, 0), (0, 0, 1), (1, 0, 0)), ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)), ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
]
positions, normals, indices = [], [], []
for n, u, v in faces:
    base = len(positions)
    for su, sv in [(-1, -1), (1, -1), (1, 1), (-1, 1)]:
        positions.append(tuple(0.5 * (n[i] + su * u[i] + sv * v[i]) for i in range(3)))
        normals.append(n)
    indices += [base, base + 1, base + 2, base, base + 2, base + 3]
blob = b"".join(struct.pack("<3f", *p) for p in positions)
blob += b"".join(struct.pack("<3f", *n) for n in normals)
blob += b"".join(struct.pack("<H", i) for i in indices)
vertex_bytes = 12 * len(positions)
gltf = {
    "asset": {"version": "2.0", "generator": "caustic scripts/make-variants-scene.py"},
    "extensionsUsed": ["KHR_materials_variants"],
    "extensions": {"KHR_materials_variants": {"variants": [{"name": "red"}, {"name": "blue"}]}},
    "buffers": [{"byteLength": len(blob),
                 "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}],
    "bufferViews": [
        {"buffer": 0, "byteOffset": 0, "byteLength": vertex_bytes},
        {"buffer": 0, "byteOffset": vertex_bytes, "byteLength": vertex_bytes},
        {"buffer": 0, "byteOffset": 2 * vertex_bytes, "byteLength": 2 * len(indices)},
    ],
    "accessors": [
        {"bufferView": 0, "componentType": 5126, "count": len(positions), "type": "VEC3",
         "min": [-0.5] * 3, "max": [0.5] * 3},
        {"bufferView": 1, "componentType": 5126, "count": len(normals), "type": "VEC3"},
        {"bufferView": 2, "componentType": 5123, "count": len(indices), "type": "SCALAR"},
    ],
    "materials": [
        {"name": "grey", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1], "metallicFactor": 0}},
        {"name": "red", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.05, 0.05, 1], "metallicFactor": 0}},
        {"name": "blue", "pbrMetallicRoughness": {"baseColorFactor": [0.05, 0.05, 0.8, 1], "metallicFactor": 0}},
    ],
    "meshes": [{"name": "cube", "primitives": [{
        "attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2, "material": 0,
        "extensions": {"KHR_materials_variants": {"mappings": [
            {"material": 1, "variants": [0]}, {"material": 2, "variants": [1]}]}}}]}],
    "nodes": [{"name": "cube", "mesh": 0}],
    "scenes": [{"nodes": [0]}],
    "scene": 0,
}
out = pathlib.Path(__file__).resolve().parent.parent / "tests/data/scenes/variants.gltf"
out.write_text(json.dumps(gltf, indent=1) + "\n")
print(out)
