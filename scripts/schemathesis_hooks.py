"""Schemathesis hooks for tests/clients.rs (SCHEMATHESIS_HOOKS names this file).

A job needs a scene that renders, which a generator cannot guess: positive
JSON submissions get this one (a sphere under a lamp), so that what is
fuzzed is their settings, and the stateful phase has jobs to follow the
document's links of. Negative cases and multipart bodies keep their
generated scenes, which the server must refuse.
"""

import schemathesis

SCENE = {
    "camera": {"position": [0, 1, 3.4], "look_at": [0, 1, 0], "vfov": 40},
    "materials": {
        "white": {"type": "diffuse", "albedo": [0.7, 0.7, 0.7]},
        "light": {"type": "emissive", "emission": [10, 10, 10]},
    },
    "shapes": [
        {"type": "sphere", "center": [0, 1, 0], "radius": 0.5, "material": "white"},
        {"type": "quad", "corner": [-0.5, 2, -0.5], "edge_u": [1, 0, 0],
         "edge_v": [0, 0, 1], "material": "light"},
    ],
}


@schemathesis.hook
def map_case(context, case):
    meta = case.meta
    positive = meta is not None and meta.generation.mode.is_positive
    if (positive and case.method == "POST" and case.operation.path == "/api/v1/jobs"
            and case.media_type == "application/json" and isinstance(case.body, dict)
            and "scene" in case.body):
        case.body["scene"] = SCENE
    return case
