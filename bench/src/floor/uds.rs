//! The floor over plain Unix domain stream sockets (standard library only), the version a user
//! might write instead of iceoryx2.
//!
//! The coordinator listens on `c.sock` in a directory of its own; every agent listens on
//! `a<i>.sock`, connects to the coordinator and says hello. Once every agent has said hello the
//! coordinator sends the start-up barrier; each agent then connects to each neighbour's
//! listener (one outgoing stream per neighbour it writes to) and accepts one stream from each
//! neighbour (to read from), sends its initial sample and reports ready.
//!
//! A round: the coordinator writes the tick to every agent's stream, then reads one report
//! from every stream in turn (a blocking read on the agent it is waiting for). An agent blocks
//! reading the tick, reads one sample from each incoming stream, writes its own to each
//! outgoing stream and writes its report. Messages are fixed-size little-endian records, so
//! each is one `write` and, in the normal case, one `read`.

use super::{run_dir, Plan, RunDir, Spawn, WAIT};
use crate::procs::Memory;
use anyhow::{bail, Result};
use dptco_wire::message::{Done, DoneKind, TickKind, WireTick};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::{Duration, Instant};

const TICK_BYTES: usize = 56;
const DONE_BYTES: usize = 32;
/// Round number, stage and sender ahead of the values of an estimate.
const ESTIMATE_HEADER_BYTES: usize = 16;

fn encode_tick(t: &WireTick) -> [u8; TICK_BYTES] {
    let mut b = [0u8; TICK_BYTES];
    b[0..4].copy_from_slice(&t.kind.to_le_bytes());
    b[4..8].copy_from_slice(&t.stage.to_le_bytes());
    b[8..16].copy_from_slice(&t.k.to_le_bytes());
    for (i, v) in [t.t, t.t_next, t.s, t.h, t.mu].iter().enumerate() {
        b[16 + 8 * i..24 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    b
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn decode_tick(b: &[u8; TICK_BYTES]) -> WireTick {
    WireTick {
        kind: u32_at(b, 0),
        stage: u32_at(b, 4),
        k: u64_at(b, 8),
        t: f64_at(b, 16),
        t_next: f64_at(b, 24),
        s: f64_at(b, 32),
        h: f64_at(b, 40),
        mu: f64_at(b, 48),
    }
}

fn encode_done(d: &Done) -> [u8; DONE_BYTES] {
    let mut b = [0u8; DONE_BYTES];
    b[0..8].copy_from_slice(&d.k.to_le_bytes());
    b[8..12].copy_from_slice(&d.stage.to_le_bytes());
    b[12..16].copy_from_slice(&d.agent.to_le_bytes());
    b[16..20].copy_from_slice(&d.status.to_le_bytes());
    b[20..24].copy_from_slice(&d.kind.to_le_bytes());
    b[24..32].copy_from_slice(&d.error_norm.to_le_bytes());
    b
}

fn decode_done(b: &[u8; DONE_BYTES]) -> Done {
    Done {
        k: u64_at(b, 0),
        stage: u32_at(b, 8),
        agent: u32_at(b, 12),
        status: u32_at(b, 16),
        kind: u32_at(b, 20),
        error_norm: f64_at(b, 24),
    }
}

fn done(kind: DoneKind, k: u64, agent: u32) -> Done {
    Done {
        k,
        stage: 0,
        agent,
        status: Done::STATUS_OK,
        kind: kind as u32,
        error_norm: 0.0,
    }
}

fn read_done(stream: &mut UnixStream) -> Result<Done> {
    let mut b = [0u8; DONE_BYTES];
    stream.read_exact(&mut b)?;
    Ok(decode_done(&b))
}

/// Coordinator side; returns the wall time of the timed rounds and the agents' memory.
pub fn coordinator(plan: &Plan, spawn: Spawn) -> Result<(Duration, Vec<Memory>)> {
    let n = plan.n();
    let run_dir = RunDir::create(&plan.run)?;
    let dir = run_dir.path();
    let listener = UnixListener::bind(dir.join("c.sock"))?;
    let agents = spawn()?;
    let mut streams: Vec<Option<UnixStream>> = (0..n).map(|_| None).collect();
    for _ in 0..n {
        let (mut s, _) = listener.accept()?;
        s.set_read_timeout(Some(WAIT))?;
        let hello = read_done(&mut s)?;
        let i = hello.agent as usize;
        if hello.kind != DoneKind::Hello as u32 || i >= n || streams[i].is_some() {
            bail!("unexpected hello {hello:?}");
        }
        streams[i] = Some(s);
    }
    let mut streams: Vec<UnixStream> = streams.into_iter().flatten().collect();
    let broadcast = |streams: &mut [UnixStream], tick: &WireTick| -> Result<()> {
        let b = encode_tick(tick);
        for s in streams.iter_mut() {
            s.write_all(&b)?;
        }
        Ok(())
    };
    let collect = |streams: &mut [UnixStream], kind: DoneKind, k: u64| -> Result<()> {
        for s in streams.iter_mut() {
            let d = read_done(s)?;
            if d.kind != kind as u32 || d.k != k || d.status != Done::STATUS_OK {
                bail!("unexpected report {d:?} while collecting {kind:?} of round {k}");
            }
        }
        Ok(())
    };
    broadcast(&mut streams, &WireTick::control(TickKind::Connected, 0))?;
    collect(&mut streams, DoneKind::Ready, 0)?;
    let start = Instant::now();
    for k in 0..plan.rounds {
        let tick = WireTick {
            kind: TickKind::Run as u32,
            k,
            ..WireTick::default()
        };
        broadcast(&mut streams, &tick)?;
        collect(&mut streams, DoneKind::Round, k)?;
    }
    let wall = start.elapsed();
    let memory = agents.memory();
    broadcast(&mut streams, &WireTick::stop(plan.rounds))?;
    agents.wait()?;
    Ok((wall, memory))
}

/// Agent side.
pub fn agent(plan: &Plan, index: usize) -> Result<()> {
    let dir = run_dir(&plan.run);
    let neighbours = &plan.neighbours[index];
    let listener = UnixListener::bind(dir.join(format!("a{index}.sock")))?;
    let mut coordinator = UnixStream::connect(dir.join("c.sock"))?;
    coordinator.set_read_timeout(Some(WAIT))?;
    let me = index as u32;
    coordinator.write_all(&encode_done(&done(DoneKind::Hello, 0, me)))?;
    let mut tick_bytes = [0u8; TICK_BYTES];
    coordinator.read_exact(&mut tick_bytes)?;
    if decode_tick(&tick_bytes).kind != TickKind::Connected as u32 {
        bail!("agent {index}: expected the start-up barrier");
    }
    let mut outgoing = Vec::with_capacity(neighbours.len());
    for &j in neighbours {
        let mut s = UnixStream::connect(dir.join(format!("a{j}.sock")))?;
        s.write_all(&me.to_le_bytes())?;
        outgoing.push(s);
    }
    let mut incoming: Vec<Option<UnixStream>> = neighbours.iter().map(|_| None).collect();
    for _ in neighbours {
        let (mut s, _) = listener.accept()?;
        s.set_read_timeout(Some(WAIT))?;
        let mut id = [0u8; 4];
        s.read_exact(&mut id)?;
        let from = u32::from_le_bytes(id) as usize;
        let Some(slot) = neighbours.iter().position(|&j| j == from) else {
            bail!("agent {index}: connection from non-neighbour {from}");
        };
        incoming[slot] = Some(s);
    }
    let mut incoming: Vec<UnixStream> = incoming.into_iter().flatten().collect();

    let own = plan.value_of(index);
    let len = ESTIMATE_HEADER_BYTES + 8 * plan.dim;
    let mut message = vec![0u8; len];
    for (d, v) in own.iter().enumerate() {
        message[16 + 8 * d..24 + 8 * d].copy_from_slice(&v.to_le_bytes());
    }
    message[12..16].copy_from_slice(&me.to_le_bytes());
    let mut publish = |message: &mut [u8], k: u64| -> Result<()> {
        message[0..8].copy_from_slice(&k.to_le_bytes());
        for s in &mut outgoing {
            s.write_all(message)?;
        }
        Ok(())
    };
    publish(&mut message, 0)?;
    coordinator.write_all(&encode_done(&done(DoneKind::Ready, 0, me)))?;
    let mut received = vec![0u8; len];
    let mut inputs = vec![vec![0.0; plan.dim]; neighbours.len()];
    loop {
        coordinator.read_exact(&mut tick_bytes)?;
        let tick = decode_tick(&tick_bytes);
        if tick.kind != TickKind::Run as u32 {
            return Ok(());
        }
        for (s, slot) in incoming.iter_mut().zip(&mut inputs) {
            s.read_exact(&mut received)?;
            if u64_at(&received, 0) != tick.k {
                bail!(
                    "agent {index}: sample of round {} in round {}",
                    u64_at(&received, 0),
                    tick.k
                );
            }
            for (d, v) in slot.iter_mut().enumerate() {
                *v = f64_at(&received, 16 + 8 * d);
            }
        }
        publish(&mut message, tick.k + 1)?;
        coordinator.write_all(&encode_done(&done(DoneKind::Round, tick.k, me)))?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip() {
        let t = WireTick {
            kind: 0,
            stage: 3,
            k: 77,
            t: 0.5,
            t_next: 0.6,
            s: 1.5,
            h: 0.1,
            mu: 2.0,
        };
        assert_eq!(decode_tick(&encode_tick(&t)), t);
        let d = done(DoneKind::Ready, 9, 4);
        assert_eq!(decode_done(&encode_done(&d)), d);
    }
}
