//! Index checks on a glTF document's JSON before the `gltf` crate sees it: its validation
//! indexes some arrays (mesh attributes' accessors) and its accessors unwrap others (an
//! animation target's node), so an index past the end would panic instead of failing.

use serde_json::Value;

/// Where each index field points: (path of the field from a top-level array's element,
/// the top-level array it indexes). `*` walks every element of an array or every value of
/// an object.
const REFERENCES: &[(&str, &[&str], &str)] = &[
    ("scenes", &["nodes", "*"], "nodes"),
    ("nodes", &["children", "*"], "nodes"),
    ("nodes", &["mesh"], "meshes"),
    ("nodes", &["skin"], "skins"),
    ("nodes", &["camera"], "cameras"),
    (
        "meshes",
        &["primitives", "*", "attributes", "*"],
        "accessors",
    ),
    ("meshes", &["primitives", "*", "indices"], "accessors"),
    ("meshes", &["primitives", "*", "material"], "materials"),
    (
        "meshes",
        &["primitives", "*", "targets", "*", "*"],
        "accessors",
    ),
    ("skins", &["joints", "*"], "nodes"),
    ("skins", &["inverseBindMatrices"], "accessors"),
    ("skins", &["skeleton"], "nodes"),
    ("animations", &["channels", "*", "target", "node"], "nodes"),
    ("animations", &["samplers", "*", "input"], "accessors"),
    ("animations", &["samplers", "*", "output"], "accessors"),
    ("accessors", &["bufferView"], "bufferViews"),
    (
        "accessors",
        &["sparse", "indices", "bufferView"],
        "bufferViews",
    ),
    (
        "accessors",
        &["sparse", "values", "bufferView"],
        "bufferViews",
    ),
    ("bufferViews", &["buffer"], "buffers"),
    ("images", &["bufferView"], "bufferViews"),
    ("textures", &["source"], "images"),
    ("textures", &["sampler"], "samplers"),
];

fn len(doc: &Value, key: &str) -> usize {
    doc.get(key).and_then(Value::as_array).map_or(0, Vec::len)
}

/// Visits every value at `path` below `v`, with its place (`a[1].b.c`).
fn walk<'a>(v: &'a Value, path: &[&str], place: String, out: &mut Vec<(String, &'a Value)>) {
    let Some((head, rest)) = path.split_first() else {
        out.push((place, v));
        return;
    };
    match (*head, v) {
        ("*", Value::Array(a)) => {
            for (i, x) in a.iter().enumerate() {
                walk(x, rest, format!("{place}[{i}]"), out);
            }
        }
        ("*", Value::Object(m)) => {
            for (k, x) in m {
                walk(x, rest, format!("{place}.{k}"), out);
            }
        }
        (key, Value::Object(m)) => {
            if let Some(x) = m.get(key) {
                walk(x, rest, format!("{place}.{key}"), out);
            }
        }
        _ => {}
    }
}

/// The first index that is not a whole number below the length of the array it points
/// into, as (place, problem); also each channel's sampler against its animation's samplers.
pub fn check(doc: &Value) -> Result<(), (String, String)> {
    let index_in = |place: &str, v: &Value, n: usize, what: &str| match v.as_u64() {
        Some(i) if (i as usize) < n => Ok(()),
        _ => Err((
            place.to_string(),
            format!("index {v} is not one of the {n} {what}"),
        )),
    };
    for (top, path, target) in REFERENCES {
        let n = len(doc, target);
        let Some(items) = doc.get(*top).and_then(Value::as_array) else {
            continue;
        };
        for (i, item) in items.iter().enumerate() {
            let mut found = Vec::new();
            walk(item, path, format!("{top}[{i}]"), &mut found);
            for (place, v) in found {
                index_in(&place, v, n, target)?;
            }
        }
    }
    if let Some(scene) = doc.get("scene") {
        index_in("scene", scene, len(doc, "scenes"), "scenes")?;
    }
    for (i, anim) in doc
        .get("animations")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .enumerate()
    {
        let n = anim
            .get("samplers")
            .and_then(Value::as_array)
            .map_or(0, Vec::len);
        let mut found = Vec::new();
        walk(
            anim,
            &["channels", "*", "sampler"],
            format!("animations[{i}]"),
            &mut found,
        );
        for (place, v) in found {
            index_in(&place, v, n, "samplers of the animation")?;
        }
        // The gltf crate does not validate a channel's path and unwraps it when read.
        let mut paths = Vec::new();
        walk(
            anim,
            &["channels", "*", "target", "path"],
            format!("animations[{i}]"),
            &mut paths,
        );
        for (place, v) in paths {
            if !matches!(
                v.as_str(),
                Some("translation" | "rotation" | "scale" | "weights")
            ) {
                return Err((
                    place,
                    format!("{v} is not translation, rotation, scale or weights"),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn doc() -> Value {
        json!({
            "nodes": [{"children": [1], "mesh": 0, "skin": 0}, {}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1}}]}],
            "skins": [{"joints": [0, 1]}],
            "accessors": [{"bufferView": 0}, {"bufferView": 0}],
            "bufferViews": [{"buffer": 0}],
            "buffers": [{}],
            "animations": [{"channels": [{"sampler": 0, "target": {"node": 1}}],
                            "samplers": [{"input": 0, "output": 1}]}],
            "scenes": [{"nodes": [0]}],
            "scene": 0
        })
    }

    #[test]
    fn valid_indices_pass_and_each_bad_one_is_named() {
        assert_eq!(check(&doc()), Ok(()));
        let cases: [(&str, Value, &str); 6] = [
            (
                "/meshes/0/primitives/0/attributes/POSITION",
                json!(99),
                "meshes[0].primitives[0].attributes.POSITION",
            ),
            (
                "/animations/0/channels/0/target/node",
                json!(77),
                "animations[0].channels[0].target.node",
            ),
            (
                "/animations/0/channels/0/sampler",
                json!(1),
                "animations[0].channels[0].sampler",
            ),
            ("/nodes/0/children/0", json!(-1), "nodes[0].children[0]"),
            ("/skins/0/joints/1", json!(1.5), "skins[0].joints[1]"),
            ("/scene", json!(3), "scene"),
        ];
        for (pointer, bad, place) in cases {
            let mut d = doc();
            *d.pointer_mut(pointer).unwrap() = bad;
            let (p, problem) = check(&d).unwrap_err();
            assert_eq!(p, place, "{problem}");
            assert!(problem.contains("index"), "{problem}");
        }
        // A channel path the gltf crate would unwrap (a fuzz finding).
        let mut d = doc();
        d["animations"][0]["channels"][0]["target"]["path"] = json!("translapion");
        let (p, problem) = check(&d).unwrap_err();
        assert_eq!(p, "animations[0].channels[0].target.path", "{problem}");
        d["animations"][0]["channels"][0]["target"]["path"] = json!("rotation");
        assert_eq!(check(&d), Ok(()));
    }
}
