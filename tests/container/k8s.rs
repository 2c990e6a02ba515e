//! The Kubernetes manifests, checked offline: against the Kubernetes API's
//! schemas (kubernetes-validate from PyPI, strict: an unknown field fails),
//! and the GPU worker for what makes it get a GPU's Vulkan driver.

use crate::support::repo;
use serde_json::Value;
use std::process::{Command, Output};

const MANIFESTS: &[&str] = &[
    "deploy/k8s/front-end.yaml",
    "deploy/k8s/worker-gpu.yaml",
    "deploy/k8s/worker-lavapipe.yaml",
];

/// Python with kubernetes-validate (and its PyYAML) on its path.
fn python(args: &[&str]) -> Output {
    let path = std::env::var("CAUSTIC_KUBE_VALIDATE_PATH")
        .expect("CAUSTIC_KUBE_VALIDATE_PATH names kubernetes-validate's folder (scripts/test.sh installs it)");
    Command::new("python3")
        .args(args)
        .env("PYTHONPATH", path)
        .current_dir(repo(""))
        .output()
        .expect("python3")
}

#[test]
fn the_kubernetes_manifests_validate_against_the_api_schemas() {
    let out = python(&[&["-m", "kubernetes_validate", "--strict"], MANIFESTS].concat());
    let said =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    println!("{said}");
    assert!(out.status.success(), "{said}");
    for manifest in MANIFESTS {
        assert!(
            said.contains(&format!("{manifest} passed")),
            "{manifest} was not checked: {said}"
        );
    }
}

/// The documents of a YAML file, as JSON.
fn documents(file: &str) -> Vec<Value> {
    let out = python(&[
        "-c",
        "import sys, json, yaml; print(json.dumps(list(yaml.safe_load_all(open(sys.argv[1])))))",
        file,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_gpu_worker_requests_a_gpu_and_the_nvidia_vulkan_driver() {
    let deployment = &documents("deploy/k8s/worker-gpu.yaml")[0];
    let container = &deployment["spec"]["template"]["spec"]["containers"][0];
    assert_eq!(
        container["resources"]["limits"]["nvidia.com/gpu"], 1,
        "{container}"
    );
    let args: Vec<&str> = container["args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert!(
        args.windows(2).any(|w| w == ["--adapter", "gpu"]),
        "not pinned to a GPU: {args:?}"
    );
    let capabilities = container["env"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "NVIDIA_DRIVER_CAPABILITIES")
        .and_then(|e| e["value"].as_str())
        .expect("NVIDIA_DRIVER_CAPABILITIES");
    for needed in ["compute", "graphics"] {
        assert!(
            capabilities.split(',').any(|c| c == needed),
            "{needed} missing from {capabilities}"
        );
    }
    // The lavapipe workers take no GPU from the scheduler.
    let lavapipe = &documents("deploy/k8s/worker-lavapipe.yaml")[0];
    let limits = &lavapipe["spec"]["template"]["spec"]["containers"][0]["resources"]["limits"];
    assert!(limits.get("nvidia.com/gpu").is_none(), "{limits}");
}
