//! `zenoh-intruder`: a foreign zenoh session for the fault tests. It connects to a run's
//! endpoint as a client, without the run key, and publishes on one key expression of the run
//! every 20 ms until it is killed: either bytes that are not a dptco message at all, or a
//! well-formed envelope sealed under a key of its own.
//!
//! ```text
//! zenoh-intruder ENDPOINT KEY_EXPR (garbage|forged-tick|forged-estimate)
//! ```

use dptco_wire::envelope::{seal, NetMessage, RunKey};
use dptco_wire::message::{EstimateHeader, TickKind, WireTick};
use std::time::Duration;
use zenoh::Wait;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, endpoint, key, kind] = &args[..] else {
        eprintln!("usage: zenoh-intruder ENDPOINT KEY_EXPR (garbage|forged-tick|forged-estimate)");
        std::process::exit(2);
    };
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, k: &str, v: String| {
        config.insert_json5(k, &v).expect("a valid setting");
    };
    set(&mut config, "mode", "\"client\"".into());
    set(
        &mut config,
        "connect/endpoints",
        format!("[\"{endpoint}\"]"),
    );
    set(&mut config, "scouting/multicast/enabled", "false".into());
    let session = zenoh::open(config).wait().expect("connect to the run");
    let publisher = session
        .declare_publisher(key.clone())
        .wait()
        .expect("declare a publisher");
    let own_key = RunKey::from_bytes([0x5a; 32]);
    println!("intruder-connected");
    for k in 0u64.. {
        let bytes = match kind.as_str() {
            "garbage" => b"not a dptco message".to_vec(),
            "forged-tick" => seal(
                &own_key,
                key,
                &NetMessage::Tick(WireTick {
                    kind: TickKind::Run as u32,
                    stage: 0,
                    k: 1_000_000 + k,
                    t: 0.5,
                    t_next: 0.6,
                    s: 1.0,
                    h: 0.1,
                    mu: 2.0,
                }),
            ),
            "forged-estimate" => {
                let agent = key
                    .rsplit('/')
                    .next()
                    .and_then(|j| j.parse().ok())
                    .unwrap_or(0);
                seal(
                    &own_key,
                    key,
                    &NetMessage::Estimate {
                        header: EstimateHeader {
                            k: k / 4,
                            stage: (k % 4) as u32,
                            agent,
                        },
                        varpi: vec![123.0; 2],
                    },
                )
            }
            other => {
                eprintln!("unknown kind {other}");
                std::process::exit(2);
            }
        };
        publisher.put(bytes).wait().expect("publish");
        std::thread::sleep(Duration::from_millis(20));
    }
}
