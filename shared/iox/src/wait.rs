//! Waiting and liveness: every wait of a link blocks on an iceoryx2 listener ([`wait_on`])
//! and wakes at least every [`crate::LIVENESS_PERIOD`], when the waiting process checks its
//! peers' nodes ([`liveness_of`], [`liveness_and_pids`]). A node found dead has its stale
//! resources removed, which also wakes the listeners of its services with the peer-dead event.

use crate::error::{IoxCause, IpcError};
use crate::names::{Svc, EVENT_PEER_DEAD};
use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use std::time::Duration;

/// State of a named node, as seen by `Node::list`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Liveness {
    /// Listed, and its process lives.
    Alive,
    /// Listed, but its process died.
    Dead,
    /// Not listed.
    Absent,
}

/// Lists the run's nodes and returns the state of each name in `names`. Dead nodes of those
/// names have their stale resources removed, which also wakes listeners with the
/// peer-dead event.
pub(crate) fn liveness_of(
    config: &Config,
    run: &str,
    names: &[String],
) -> Result<Vec<Liveness>, IpcError> {
    liveness_and_pids(config, run, names).map(|(states, _)| states)
}

/// [`liveness_of`], plus the process id of each name's live node.
///
/// Listing costs a few file operations per node of the run, so a check of one peer grows with
/// `N`; [`crate::AgentLink`] lists only until it knows the coordinator's process id.
pub(crate) fn liveness_and_pids(
    config: &Config,
    run: &str,
    names: &[String],
) -> Result<(Vec<Liveness>, Vec<Option<i32>>), IpcError> {
    let mut states = vec![Liveness::Absent; names.len()];
    let mut pids = vec![None; names.len()];
    let mut dead = Vec::new();
    list_nodes(config, run, |state| match &state {
        NodeState::Alive(view) => {
            if let Some((i, d)) = view
                .details()
                .as_ref()
                .and_then(|d| Some((index_of(names, d.name())?, d)))
            {
                states[i] = Liveness::Alive;
                pids[i] = Some(d.process_id().value());
            }
        }
        NodeState::Dead(view) => {
            if let Some(i) = view
                .details()
                .as_ref()
                .and_then(|d| index_of(names, d.name()))
            {
                if states[i] != Liveness::Alive {
                    states[i] = Liveness::Dead;
                }
                dead.push(view.clone());
            }
        }
        NodeState::Inaccessible(_) | NodeState::Undefined(_) => (),
    })?;
    for view in dead {
        if let Err(e) = view.try_remove_stale_resources() {
            tracing::debug!(run, "stale resources of a dead node not removed: {e:?}");
        }
    }
    Ok((states, pids))
}

/// Calls `each` with the state of every node in the domain `config` of run `run`.
pub(crate) fn list_nodes(
    config: &Config,
    run: &str,
    mut each: impl FnMut(NodeState<Svc>),
) -> Result<(), IpcError> {
    Node::<Svc>::list(config, |state| {
        each(state);
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::NodeList {
        run: run.to_owned(),
        cause: e.into(),
    })
}

/// Position of `name` in `names`.
fn index_of(names: &[String], name: &NodeName) -> Option<usize> {
    names.iter().position(|n| n == name.as_str())
}

/// Waits on `listener` for at most `timeout`; returns whether the peer-dead event was seen.
/// A return without any activation is normal (notifications are coalesced).
///
/// iceoryx2's own `Listener::timed_wait` puts the socket into blocking mode, sets its receive
/// timeout and puts it back into non-blocking mode on every call, seven system calls per wait.
/// This wait makes four: it takes pending notifications without blocking, and only if there
/// were none it blocks in `ppoll` on the listener's socket, then takes what woke it. The first
/// step is needed for correctness: a notifier sends a datagram only when the listener's
/// notification state is idle, and a take that races with a notifier can leave the state
/// "notified" with the datagram already consumed; later notifications then send nothing until
/// the next take resets the state. A take that finds no activation leaves the state idle or a
/// datagram on its way (iceoryx2 0.10, `iceoryx2_cal::event::common`), so blocking is safe.
pub(crate) fn wait_on(
    listener: &Listener<Svc>,
    service: &str,
    timeout: Duration,
) -> Result<bool, IpcError> {
    wait_on_any(&[(listener, service)], timeout)
}

/// [`wait_on`] for several listeners at once (an agent's wake-up and clock listeners under
/// the per-tick protocol): takes pending notifications from every listener and returns if any
/// had one; otherwise blocks in one `ppoll` on all their sockets, then takes from every
/// listener. Each listener thus follows the take, block, take rule of [`wait_on`]. Returns
/// whether the peer-dead event was seen on any of them.
pub(crate) fn wait_on_any(
    listeners: &[(&Listener<Svc>, &str)],
    timeout: Duration,
) -> Result<bool, IpcError> {
    let mut peer_dead = false;
    let take_all = |peer_dead: &mut bool| -> Result<u64, IpcError> {
        let mut taken = 0;
        for (listener, service) in listeners {
            taken += take(listener, service, peer_dead)?;
        }
        Ok(taken)
    };
    if take_all(&mut peer_dead)? > 0 {
        return Ok(peer_dead);
    }
    let ports: Vec<&Listener<Svc>> = listeners.iter().map(|(l, _)| *l).collect();
    poll_listeners(&ports, timeout).map_err(|e| IpcError::Receive {
        service: listeners
            .iter()
            .map(|(_, s)| *s)
            .collect::<Vec<_>>()
            .join(", "),
        cause: IoxCause::Poll(e),
    })?;
    take_all(&mut peer_dead)?;
    Ok(peer_dead)
}

/// Takes the pending notifications of `listener` without blocking; sets `peer_dead` if one
/// was the peer-dead event. Returns how many it took.
fn take(listener: &Listener<Svc>, service: &str, peer_dead: &mut bool) -> Result<u64, IpcError> {
    match listener.try_wait(|activation| {
        if activation.id == EVENT_PEER_DEAD {
            *peer_dead = true;
        }
    }) {
        Ok(n) => Ok(n),
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
        Err(e) => Err(IpcError::Receive {
            service: service.to_owned(),
            cause: e.into(),
        }),
    }
}

/// Blocks until `listener`'s socket is readable or `timeout` passes; a signal (`EINTR`) ends
/// the wait early without an error. Only safe to call right after a non-blocking take
/// (`Listener::try_wait`) that found nothing: a take racing with a notifier can leave the
/// listener notified with no datagram on its way, and blocking then would miss the
/// notification. The links' own wait does exactly this take, block, take.
pub fn poll_listener<S: iceoryx2::service::Service>(
    listener: &Listener<S>,
    timeout: Duration,
) -> std::io::Result<()>
where
    Listener<S>: FileDescriptorBased,
{
    poll_listeners(&[listener], timeout)
}

/// [`poll_listener`] on several listeners: blocks until one of their sockets is readable or
/// `timeout` passes. The same rule holds for each listener: call it only right after a
/// non-blocking take on every one of them found nothing.
pub fn poll_listeners<S: iceoryx2::service::Service>(
    listeners: &[&Listener<S>],
    timeout: Duration,
) -> std::io::Result<()>
where
    Listener<S>: FileDescriptorBased,
{
    let mut pollfds: Vec<libc::pollfd> = listeners
        .iter()
        .map(|listener| libc::pollfd {
            // SAFETY: the descriptor belongs to `listener`, which outlives this call.
            fd: unsafe { listener.file_descriptor().native_handle() },
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let timeout = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `pollfds.len()` valid `pollfd`s, a valid `timespec`, no signal mask to install.
    let n = pollfds.len() as libc::nfds_t;
    if unsafe { libc::ppoll(pollfds.as_mut_ptr(), n, &timeout, std::ptr::null()) } < 0 {
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
    Ok(())
}
