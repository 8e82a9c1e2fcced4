//! Real-time scheduling for a control loop's own thread.
//!
//! A 1 kHz loop at the scheduler's normal policy waits for its turn behind
//! every other runnable thread on its core: the planner's workers, zenoh's
//! runtime, a build. On a busy two-core machine that put ticks 3 to 13 ms
//! late (p99 and max). Under `SCHED_FIFO` the loop's thread runs as soon
//! as it wakes, ahead of every normal thread; it sleeps most of each tick,
//! so it takes little from them. This is what robot control stacks do with
//! their controller thread (ros2_control's controller manager asks for
//! `SCHED_FIFO` 50 and runs on when refused).
//!
//! Linux grants it to root, to a process with `CAP_SYS_NICE`, or up to an
//! `rtprio` limit (`/etc/security/limits.conf`, systemd's
//! `LimitRTPRIO=`). Refused, the loop runs at the normal policy and says so
//! once: a simulated rig on a laptop still works, only its timing is the
//! machine's.

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// The highest `SCHED_FIFO` priority accepted (Linux's range is 1 to 99).
pub const MAX_PRIORITY: u8 = 99;

/// How the calling thread is scheduled after [`raise_current_thread`].
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub enum Scheduling {
    /// The normal policy, as asked (priority 0).
    #[default]
    Normal,
    /// `SCHED_FIFO` at this priority.
    Fifo(u8),
    /// `SCHED_FIFO` was asked for and refused: the normal policy, and why.
    Refused {
        /// The priority asked for.
        asked: u8,
        /// The system's answer.
        why: String,
    },
}

/// A config's `realtime_priority` (none: the rig's default): at most
/// [`MAX_PRIORITY`], 0 for the normal policy.
pub fn check_priority(priority: Option<u8>) -> Result<(), String> {
    match priority {
        Some(p) if p > MAX_PRIORITY => Err(format!(
            "realtime_priority {p} is above {MAX_PRIORITY} (0: normal scheduling)"
        )),
        _ => Ok(()),
    }
}

/// Put the calling thread under `SCHED_FIFO` at `priority` (1 to 99); 0
/// leaves it at the normal policy. Never fails: a refusal is returned as
/// [`Scheduling::Refused`] and the thread keeps its policy. Priorities
/// above [`MAX_PRIORITY`] are refused without asking the system
/// (`BridgeConfig::validate` refuses them first).
pub fn raise_current_thread(priority: u8) -> Scheduling {
    if priority == 0 {
        return Scheduling::Normal;
    }
    let refused = |why: String| Scheduling::Refused {
        asked: priority,
        why,
    };
    if priority > MAX_PRIORITY {
        return refused(format!("priority {priority} is above {MAX_PRIORITY}"));
    }
    let value = match ThreadPriorityValue::try_from(priority) {
        Ok(v) => v,
        Err(e) => return refused(e),
    };
    fifo(value).map_or_else(refused, |()| Scheduling::Fifo(priority))
}

#[cfg(unix)]
fn fifo(value: ThreadPriorityValue) -> Result<(), String> {
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("{e:?}"))
}

#[cfg(not(unix))]
fn fifo(_: ThreadPriorityValue) -> Result<(), String> {
    Err("SCHED_FIFO is a POSIX policy; this platform's loop runs at its normal priority".into())
}

/// [`raise_current_thread`], logged: at debug when granted or not asked,
/// as a warning (with what to do) when refused. `what` names the loop.
pub fn raise_current_thread_logged(priority: u8, what: &str) -> Scheduling {
    let s = raise_current_thread(priority);
    match &s {
        Scheduling::Normal => tracing::debug!("{what}: normal scheduling (realtime_priority 0)"),
        Scheduling::Fifo(p) => tracing::debug!("{what}: SCHED_FIFO {p}"),
        Scheduling::Refused { asked, why } => tracing::warn!(
            "{what}: SCHED_FIFO {asked} refused ({why}); it runs at normal priority, its ticks \
             as late as the machine makes them. Grant CAP_SYS_NICE or an rtprio limit, or set \
             realtime_priority = 0 to ask for none"
        ),
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_asks_for_nothing_and_out_of_range_is_refused_without_asking() {
        let s = std::thread::spawn(|| raise_current_thread(0)).join();
        assert_eq!(s.ok(), Some(Scheduling::Normal));
        let s = std::thread::spawn(|| raise_current_thread(100)).join();
        match s.ok() {
            Some(Scheduling::Refused { asked: 100, why }) => assert!(why.contains("99"), "{why}"),
            other => panic!("{other:?}"),
        }
    }

    /// Granted or refused, the answer is the policy the thread really has.
    #[cfg(target_os = "linux")]
    #[test]
    fn the_answer_is_the_threads_policy() {
        let s = std::thread::spawn(|| {
            let s = raise_current_thread(10);
            (s, thread_priority::thread_schedule_policy())
        })
        .join();
        let Ok((s, policy)) = s else {
            panic!("the thread panicked")
        };
        let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
        match s {
            Scheduling::Fifo(10) => assert_eq!(policy.ok(), Some(fifo)),
            Scheduling::Refused { asked: 10, .. } => assert_ne!(policy.ok(), Some(fifo)),
            other => panic!("{other:?}"),
        }
    }
}
