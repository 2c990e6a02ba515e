//! JetStream object-store throughput for accumulation-sized objects: puts
//! then gets N objects of SIZE MiB (incompressible bytes, as accumulations
//! nearly are after deflate) through the cluster's own client code.
//!
//! nats-server -js -sd /tmp/ns -p 4333 &
//! cargo run --release --example nats_throughput -- nats://127.0.0.1:4333 [SIZE_MIB N]
//! Prints one JSON object; docs/benchmarks.md ("The cluster") uses it.

use caustic::cluster::{Cluster, ClusterConfig};
use std::time::Instant;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let url = args.first().map_or("nats://127.0.0.1:4222", String::as_str);
    let mib: usize = args.get(1).map_or(Ok(36), |a| a.parse())?;
    let count: usize = args.get(2).map_or(Ok(8), |a| a.parse())?;
    let cluster = Cluster::connect(ClusterConfig::new(url)).await?;
    // xorshift bytes: deflate cannot shrink them, like packed film data.
    let mut x = 0x9e3779b97f4a7c15u64;
    let bytes: Vec<u8> = (0..mib << 20)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    let t = Instant::now();
    for i in 0..count {
        cluster.put_object(&format!("bench/{i}"), &bytes).await?;
    }
    let put_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    for i in 0..count {
        let got = cluster.get_object(&format!("bench/{i}")).await?;
        anyhow::ensure!(
            got.as_deref() == Some(&bytes[..]),
            "object {i} came back different"
        );
    }
    let get_s = t.elapsed().as_secs_f64();
    for i in 0..count {
        cluster.delete_object(&format!("bench/{i}")).await;
    }
    let total = (mib * count) as f64;
    println!(
        "{}",
        serde_json::json!({"object_mib": mib, "objects": count,
            "put_mib_per_s": total / put_s, "get_mib_per_s": total / get_s})
    );
    Ok(())
}
