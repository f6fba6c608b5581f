//! `spy`: a read-only observer of one run, for the privacy tests.
//!
//! ```text
//! spy --run ID --out FILE [--timeout-secs N]
//! ```
//!
//! Attaches to every service of the run with [`Observer`] (iceoryx2 service listing, one
//! subscriber or listener per service in the run's observer slot, never a publisher or a
//! notifier), prints `spy-attached <run> <services>` on stdout, then records every sample until
//! it sees the `Stop` or `Abort` tick, the coordinator's node disappears or the timeout passes.
//! It blocks on the run's event services between drains, it does not spin.
//!
//! `FILE` receives JSON lines, one record each, with a `record` field:
//!
//! * `service`: name, pattern and static limits of every service, and for pub/sub services the
//!   layout of the iceoryx2 header, user header and payload (type name, size, alignment, slice);
//! * `port`: every port of every service with its owner node (name, pid), listed when the first
//!   `Run` tick is drained, when every process of the run has connected;
//! * `publisher`: every publisher whose samples were seen, resolved to its node on its first
//!   sample; `origin` in `sample` records refers to its `id`;
//! * `sample`: every sample, in sending order per service, with `drain`, the number of the
//!   drain that received it (samples of one drain arrived between two wake-ups of the spy);
//! * `end`: why recording stopped and how many samples were recorded.
//!
//! Port and node ids are hex strings. Floating-point values are strings in Rust's shortest
//! round-trip notation, so that they parse back to the same bits.
//!
//! Exit code 0 when the `Stop` tick was seen, 1 otherwise (the file is written in both cases),
//! 2 on bad arguments.

use dptco_iox::{
    NodeInfo, ObservedSample, Observer, PortInfo, ServiceInfo, TypeInfo, COORDINATOR_NODE_NAME,
    LIVENESS_PERIOD,
};
use dptco_wire::message::{TickKind, WireMessage};
use serde_json::{json, Value};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The line printed on stdout once every service of the run has a spy port.
const ATTACHED: &str = "spy-attached";

struct Args {
    run: String,
    out: PathBuf,
    timeout: Duration,
}

fn parse_args() -> Result<Args, String> {
    let mut run = None;
    let mut out = None;
    let mut timeout = Duration::from_secs(300);
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--run" => run = Some(value()?),
            "--out" => out = Some(PathBuf::from(value()?)),
            "--timeout-secs" => {
                let v = value()?;
                let secs: u64 = v.parse().map_err(|e| format!("--timeout-secs {v}: {e}"))?;
                timeout = Duration::from_secs(secs);
            }
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    Ok(Args {
        run: run.ok_or("--run is required")?,
        out: out.ok_or("--out is required")?,
        timeout,
    })
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("spy: {e}\nusage: spy --run ID --out FILE [--timeout-secs N]");
            return ExitCode::from(2);
        }
    };
    match spy(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("spy: run {}: {e}", args.run);
            ExitCode::from(1)
        }
    }
}

/// Records the run; returns whether it ended with the `Stop` tick.
fn spy(args: &Args) -> Result<bool, Box<dyn std::error::Error>> {
    let mut observer = Observer::attach(&args.run)?;
    println!("{ATTACHED} {} {}", args.run, observer.services().len());
    std::io::stdout().flush()?;
    let seen = watch(&mut observer, Instant::now() + args.timeout)?;
    write_recording(&args.out, &observer, &seen)?;
    drop(observer);
    println!(
        "spy-done {} {} {}",
        args.run,
        seen.reason,
        seen.samples.len()
    );
    Ok(seen.reason == "stop")
}

/// What the spy saw of a run.
struct Seen {
    /// Every sample, in the order taken.
    samples: Vec<ObservedSample>,
    /// For each sample, the number of the drain that took it.
    drains: Vec<u64>,
    /// The ports of every service, listed at the first round's tick.
    ports: Option<Vec<PortInfo>>,
    /// How the run ended: `stop`, `abort`, `coordinator gone` or `timeout`.
    reason: &'static str,
}

/// Takes every sample until the run's last tick, its coordinator is gone or `deadline`.
fn watch(observer: &mut Observer, deadline: Instant) -> Result<Seen, Box<dyn std::error::Error>> {
    let mut seen = Seen {
        samples: Vec::new(),
        drains: Vec::new(),
        ports: None,
        reason: "",
    };
    let mut drain = 0u64;
    let mut next_check = Instant::now() + LIVENESS_PERIOD;
    let mut coordinator_gone = false;
    seen.reason = loop {
        let start = seen.samples.len();
        observer.drain(&mut seen.samples)?;
        seen.drains.resize(seen.samples.len(), drain);
        drain += 1;
        if let Some(end) = last_tick(observer, &seen.samples[start..], &mut seen.ports)? {
            break end;
        }
        let now = Instant::now();
        if now >= deadline {
            break "timeout";
        }
        if now >= next_check {
            if coordinator_gone {
                break "coordinator gone";
            }
            let nodes = observer.nodes()?;
            if !nodes
                .iter()
                .any(|n| n.alive && n.name == COORDINATOR_NODE_NAME)
            {
                // The coordinator exits right after its last tick: drain once more before
                // concluding that the run ended without one.
                coordinator_gone = true;
                continue;
            }
            next_check = now + LIVENESS_PERIOD;
        }
        observer.wait(deadline.min(next_check).saturating_duration_since(now))?;
    };
    // Nothing is sent after the last tick, but take what is still buffered.
    observer.drain(&mut seen.samples)?;
    seen.drains.resize(seen.samples.len(), drain);
    Ok(seen)
}

/// Looks at newly taken samples: lists the ports at the first round's tick (into `ports`)
/// and returns how the run ended if one of them is its last tick.
fn last_tick(
    observer: &Observer,
    samples: &[ObservedSample],
    ports: &mut Option<Vec<PortInfo>>,
) -> Result<Option<&'static str>, Box<dyn std::error::Error>> {
    let mut end = None;
    for sample in samples {
        if let WireMessage::Tick(tick) = &sample.message {
            match tick.kind() {
                Some(TickKind::Run | TickKind::RunTick) if ports.is_none() => {
                    *ports = Some(observer.ports()?)
                }
                Some(TickKind::Stop) => end = Some("stop"),
                Some(TickKind::Abort) => end = Some("abort"),
                _ => (),
            }
        }
    }
    Ok(end)
}

/// Writes what the spy saw as JSON lines: services, ports, publishers, samples, the end.
fn write_recording(
    out: &std::path::Path,
    observer: &Observer,
    seen: &Seen,
) -> Result<(), Box<dyn std::error::Error>> {
    let file =
        std::fs::File::create(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let services = observer.services();
    for service in services {
        write_line(&mut w, &service_record(service))?;
    }
    for port in seen.ports.iter().flatten() {
        write_line(&mut w, &port_record("port", port))?;
    }
    for port in observer.publishers() {
        write_line(&mut w, &port_record("publisher", port))?;
    }
    for (sample, drain) in seen.samples.iter().zip(&seen.drains) {
        let mut record = sample_record(&services[sample.service], sample);
        record["drain"] = json!(drain);
        write_line(&mut w, &record)?;
    }
    write_line(
        &mut w,
        &json!({
            "record": "end",
            "run": observer.run_id(),
            "reason": seen.reason,
            "samples": seen.samples.len(),
        }),
    )?;
    w.flush()?;
    Ok(())
}

fn write_line(w: &mut impl Write, record: &Value) -> std::io::Result<()> {
    serde_json::to_writer(&mut *w, record)?;
    w.write_all(b"\n")
}

fn hex(id: u128) -> String {
    format!("{id:032x}")
}

fn float(x: f64) -> String {
    x.to_string()
}

fn type_record(t: &Option<TypeInfo>) -> Value {
    match t {
        Some(t) => json!({
            "name": t.name,
            "size": t.size,
            "alignment": t.alignment,
            "slice": t.slice,
        }),
        None => Value::Null,
    }
}

fn service_record(s: &ServiceInfo) -> Value {
    json!({
        "record": "service",
        "name": s.name,
        "pattern": s.pattern.to_string(),
        "header": type_record(&s.header),
        "user_header": type_record(&s.user_header),
        "payload": type_record(&s.payload),
        "max_writers": s.max_writers,
        "max_readers": s.max_readers,
        "max_nodes": s.max_nodes,
        "observed": s.observed,
    })
}

fn node_record(n: &Option<NodeInfo>) -> Value {
    match n {
        Some(n) => json!({ "id": hex(n.id), "name": n.name, "pid": n.pid, "alive": n.alive }),
        None => Value::Null,
    }
}

fn port_record(record: &str, p: &PortInfo) -> Value {
    json!({
        "record": record,
        "service": p.service,
        "pattern": p.pattern.to_string(),
        "role": p.role.to_string(),
        "id": hex(p.id),
        "node": node_record(&p.node),
        "max_slice_len": p.max_slice_len,
    })
}

fn sample_record(service: &ServiceInfo, s: &ObservedSample) -> Value {
    let mut record = match &s.message {
        WireMessage::Tick(t) => json!({
            "type": "tick",
            "kind": t.kind,
            "k": t.k,
            "stage": t.stage,
            "t": float(t.t),
            "t_next": float(t.t_next),
            "s": float(t.s),
            "h": float(t.h),
            "mu": float(t.mu),
        }),
        WireMessage::Done(d) => json!({
            "type": "done",
            "kind": d.kind,
            "k": d.k,
            "stage": d.stage,
            "agent": d.agent,
            "status": d.status,
            "error_norm": float(d.error_norm),
        }),
        WireMessage::Estimate { header, varpi } => json!({
            "type": "estimate",
            "k": header.k,
            "stage": header.stage,
            "agent": header.agent,
            "varpi": varpi.iter().copied().map(float).collect::<Vec<_>>(),
        }),
        WireMessage::PublicKey(k) => json!({
            "type": "public_key",
            "agent": k.agent,
            "key": k.key.iter().map(|b| format!("{b:02x}")).collect::<String>(),
        }),
    };
    record["record"] = json!("sample");
    record["service"] = json!(service.name);
    record["origin"] = json!(hex(s.origin));
    record
}
