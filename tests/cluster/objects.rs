//! The object store's two read paths: async-nats's reader (a consumer per
//! read) and the chunk-by-chunk requests `get_object` falls back to when a
//! clustered JetStream cannot make that consumer.

use super::nats::Nats;
use super::support::SERIAL;
use caustic::cluster::{Cluster, ClusterConfig};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_object_reads_the_same_by_either_path() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let cluster = Cluster::connect(ClusterConfig::new(&nats.url()))
        .await
        .unwrap();
    // Three chunks and a part (async-nats writes 128 KiB chunks), and an
    // empty object.
    let bytes: Vec<u8> = (0..3 * 131_072 + 1_000u32)
        .map(|i| (i * 7 + i / 251) as u8)
        .collect();
    for (name, content) in [("acc/j/w/0-2", &bytes[..]), ("scene/empty", &[][..])] {
        cluster.put_object(name, content).await.unwrap();
        let read = cluster.get_object(name).await.unwrap().unwrap();
        let requested = cluster.get_object_by_requests(name).await.unwrap().unwrap();
        assert_eq!(read, content, "{name}: the reader");
        assert_eq!(requested, content, "{name}: chunk by chunk");
    }
    assert_eq!(
        cluster
            .get_object_by_requests("acc/j/w/none")
            .await
            .unwrap(),
        None
    );
    cluster.delete_object("acc/j/w/0-2").await;
    assert_eq!(
        cluster.get_object_by_requests("acc/j/w/0-2").await.unwrap(),
        None
    );
}
