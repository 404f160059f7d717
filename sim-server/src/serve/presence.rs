//! Who takes part in a run, frame by frame: the slots whose liveliness token is present, and
//! for each the frames of the current episode it was sent in a row. A slot whose token
//! disappears is away (its instances are lost); one whose token comes back (an agent
//! restarted, or one reconnected through a restarted router) is sent observations again from
//! the next frame, and awaited for plans once it has a whole history: every frame of the
//! episode so far, or the last T⁻ of them. The agent declines until then by the same rule
//! (`mate_agent::vehicle`), so the server never waits for a plan that cannot come.

use mate_wire::message::FrameId;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// One stretch of a slot's absence from a run, and what it cost.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Absence {
    pub slot: u32,
    /// The frame in flight when its token disappeared.
    pub gone: FrameId,
    /// The first frame it was sent again, after its token came back.
    pub back: Option<FrameId>,
    /// The first frame after that whose plan of it was scored.
    pub planning: Option<FrameId>,
    /// Its planning instances lost from `gone` until `planning`: while away, while rebuilding
    /// its history, and the one in flight when it went.
    pub lost_instances: u64,
}

/// What a slot does in one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Its token is absent: it is sent nothing.
    Away,
    /// Sent the observation; not a planning instance.
    Observes,
    /// A planning instance, but its history is not whole yet: the instance is lost, and the
    /// observation is sent without asking for a plan.
    Rebuilding,
    /// Sent the observation, and its plan is awaited.
    Plans,
}

impl Role {
    pub fn is_sent(self) -> bool {
        self != Role::Away
    }
}

#[derive(Debug)]
pub struct Presence {
    t_past: usize,
    n_com: usize,
    alive: BTreeSet<u32>,
    /// By slot: consecutive frames of the current episode it was sent.
    streak: Vec<usize>,
    /// Slots whose token disappeared during the run, whether or not they came back.
    departed: BTreeSet<u32>,
    absences: Vec<Absence>,
}

impl Presence {
    /// `alive`: the slots present at the start.
    pub fn new(n_com: usize, t_past: usize, alive: BTreeSet<u32>) -> Self {
        Self {
            t_past,
            n_com,
            alive,
            streak: vec![0; n_com],
            departed: BTreeSet::new(),
            absences: Vec::new(),
        }
    }

    pub fn alive(&self) -> &BTreeSet<u32> {
        &self.alive
    }

    /// Slots whose token disappeared during the run.
    pub fn departed(&self) -> Vec<u32> {
        self.departed.iter().copied().collect()
    }

    pub fn absences(&self) -> &[Absence] {
        &self.absences
    }

    /// `slot` at frame `at`; `plan` when it is a planning instance there. Lost instances
    /// (away or rebuilding) are charged to the slot's open absence.
    pub fn role(&mut self, slot: u32, at: FrameId, plan: bool) -> Role {
        let s = slot as usize;
        if at.frame == 0 {
            self.streak[s] = 0;
        }
        let role = if !self.alive.contains(&slot) {
            self.streak[s] = 0;
            Role::Away
        } else {
            self.streak[s] += 1;
            if let Some(a) = self.open_absence(slot).filter(|a| a.back.is_none()) {
                a.back = Some(at);
            }
            let whole = self.streak[s] == at.frame as usize + 1 || self.streak[s] >= self.t_past;
            match (plan, whole) {
                (false, _) => Role::Observes,
                (true, false) => Role::Rebuilding,
                (true, true) => Role::Plans,
            }
        };
        if plan && role != Role::Plans {
            self.charge(slot);
        }
        role
    }

    /// Its token disappeared during frame `at`; `owed` when its plan of that frame was
    /// awaited (then lost). False if it was not alive.
    pub fn gone(&mut self, slot: u32, at: FrameId, owed: bool) -> bool {
        if !self.alive.remove(&slot) {
            return false;
        }
        self.streak[slot as usize] = 0;
        self.departed.insert(slot);
        self.absences.push(Absence {
            slot,
            gone: at,
            back: None,
            planning: None,
            lost_instances: owed as u64,
        });
        true
    }

    /// Its token appeared: it takes part again from the next frame it is sent.
    pub fn arrived(&mut self, slot: u32) {
        if (slot as usize) < self.n_com {
            self.alive.insert(slot);
        }
    }

    /// Its plan of frame `at` was scored.
    pub fn planned(&mut self, slot: u32, at: FrameId) {
        if let Some(a) = self.open_absence(slot) {
            a.planning = Some(at);
        }
    }

    /// An instance of `slot`, awaited, was lost some other way (the frame deadline, an
    /// unscorable plan): charged to its open absence, if any.
    pub fn charge(&mut self, slot: u32) {
        if let Some(a) = self.open_absence(slot) {
            a.lost_instances += 1;
        }
    }

    fn open_absence(&mut self, slot: u32) -> Option<&mut Absence> {
        self.absences
            .iter_mut()
            .rev()
            .find(|a| a.slot == slot)
            .filter(|a| a.planning.is_none())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(episode: u32, frame: u32) -> FrameId {
        FrameId { episode, frame }
    }

    #[test]
    fn a_slot_that_comes_back_plans_once_its_history_is_whole() {
        let mut p = Presence::new(2, 5, BTreeSet::from([0, 1]));
        // Planning from frame 4 (T⁻ − 1) of episode 0, as the window has it.
        for f in 0..8 {
            let want = if f >= 4 { Role::Plans } else { Role::Observes };
            assert_eq!(p.role(1, at(0, f), f >= 4), want, "{f}");
        }
        assert!(p.gone(1, at(0, 8), true));
        assert!(!p.gone(1, at(0, 8), false), "already gone");
        assert_eq!(p.role(1, at(0, 9), true), Role::Away);
        p.arrived(1);
        let roles: Vec<Role> = (10..16).map(|f| p.role(1, at(0, f), true)).collect();
        assert_eq!(&roles[..4], [Role::Rebuilding; 4]);
        assert_eq!(roles[4], Role::Plans, "five frames in a row");
        p.planned(1, at(0, 14));
        p.planned(1, at(0, 15));
        let a = &p.absences()[0];
        assert_eq!(
            (a.gone, a.back, a.planning),
            (at(0, 8), Some(at(0, 10)), Some(at(0, 14)))
        );
        assert_eq!(a.lost_instances, 1 + 1 + 4, "in flight, away, rebuilding");
        assert_eq!(p.departed(), vec![1]);
        // A new episode's frames from 0 are whole from the start.
        assert_eq!(p.role(1, at(1, 0), true), Role::Plans);
        assert_eq!(p.absences()[0].lost_instances, 6, "closed");
        // Slot 0, sent every frame of the episode, plans in each and is charged nothing.
        assert!((0..9).all(|f| p.role(0, at(1, f), true) == Role::Plans));
        assert!(p.absences().iter().all(|a| a.slot == 1));
        // Gone and back between two frames (a restart quicker than a frame): a new process,
        // so its history begins again.
        assert!(p.gone(0, at(1, 8), true));
        p.arrived(0);
        assert_eq!(p.role(0, at(1, 9), true), Role::Rebuilding);
    }

    #[test]
    fn a_slot_absent_at_the_start_joins_when_its_token_appears() {
        let mut p = Presence::new(3, 5, BTreeSet::from([0]));
        assert_eq!(p.role(2, at(0, 0), false), Role::Away);
        p.arrived(2);
        p.arrived(7); // not a slot of this run
        assert_eq!(p.alive(), &BTreeSet::from([0, 2]));
        assert_eq!(p.role(2, at(0, 1), false), Role::Observes);
        assert!(p.absences().is_empty() && p.departed().is_empty());
    }
}
