//! Stage 3 of the evaluation engine ([`super::engine`]): what one ego's query gathers. The ego
//! samples its own maps and every contributor in radio range answers, each in both
//! self-exclusion modes and from its perfect maps ([`Exchange`]), or only what one planner
//! fuses ([`Wanted`]); then the link conditions decide which replies arrive by the deadline
//! ([`Engine::apply_link`]) and the ego's node receives them as the runtime encodes them
//! ([`Engine::as_received`]).

use super::engine::{Contributor, Engine, EngineError, frame_id};
use super::planner::{Exclusion, PerExclusion, Planner};
use super::record::ReplyTally;
use mate_exchange::Received;
use mate_exchange::delivery::{self, SendQueue};
use mate_planner::sampling::sample_reply;
use mate_planner::{Dictionary, DictionaryId, Maps, Reply, Responder, SelfExclusion};
use mate_scenario::LinkKey;
use mate_wire::Pose2;
use mate_wire::compact::ReplyEncoding;
use mate_wire::message::ReplyMsg;
use std::borrow::Borrow;
use std::collections::HashMap;

/// Which replies an exchange computes. The open-loop tables score every planner on one
/// exchange; a closed-loop driver fuses one planner's replies, and computing the others costs
/// it most of its time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Wanted {
    All,
    For(Planner),
}

impl Wanted {
    fn wants(self, f: impl Fn(Planner) -> bool) -> bool {
        match self {
            Wanted::All => true,
            Wanted::For(planner) => f(planner),
        }
    }

    /// The perfect maps and the replies sampled from them.
    pub(super) fn perfect(self) -> bool {
        self.wants(|p| p == Planner::PerfectForecast)
    }

    /// The peers' replies. Their forecast replies with footprint self-exclusion are computed
    /// whenever peers are: the link conditions charge their bytes, for every planner.
    fn peers(self) -> bool {
        self.wants(|p| !matches!(p, Planner::EgoOnly | Planner::KeepSpeed))
    }

    /// The ego's own forecast reply in self-exclusion `mode`.
    fn own_forecast(self, mode: Exclusion) -> bool {
        self.wants(|p| {
            !matches!(p, Planner::PerfectForecast | Planner::KeepSpeed) && p.exclusion() == mode
        })
    }

    /// The peers' forecast replies with self-exclusion off.
    fn peers_without_exclusion(self) -> bool {
        self.peers() && self.wants(|p| p.exclusion() == Exclusion::Off)
    }
}

/// A reply an exchange did not compute ([`Wanted`]): no candidates, so a fusion that took it
/// fails on its shape instead of ranking on it.
fn not_computed() -> Reply {
    Reply::new(0, 0)
}

/// Everything one ego's query gathers: its own map sampled, and the reply of every peer in
/// radio range, each in both self-exclusion modes and from the perfect forecast.
#[derive(Clone)]
pub struct Exchange {
    /// The querying ego's slot.
    pub(super) slot: usize,
    /// Where the ego was, as its query says (the link's distance, the pose uncertainty's
    /// lever arms).
    pub(super) ego_pose: Pose2,
    /// The dictionary the ego asked about.
    pub(super) dictionary: DictionaryId,
    pub(super) own: PerExclusion<Reply>,
    pub(super) own_perfect: Reply,
    /// By ascending slot: the fusion order, and the peers of a smaller n_com come first.
    pub(super) peers: Vec<PeerReplies>,
}

#[derive(Clone)]
pub(super) struct PeerReplies {
    pub(super) slot: usize,
    /// Where the peer was when it answered, as it estimated.
    pub(super) pose: Pose2,
    pub(super) forecast: PerExclusion<Reply>,
    pub(super) perfect: Reply,
    /// The link delivered its reply by the deadline ([`Engine::apply_link`]); a reply that did
    /// not is no contribution, to any planner.
    pub(super) arrived: bool,
}

/// Each peer's send queue in one frame, by slot.
#[derive(Default)]
pub(super) struct SendBudget {
    pub(super) frame: Option<usize>,
    queues: HashMap<usize, SendQueue>,
}

impl SendBudget {
    pub(super) fn new(frame: usize) -> Self {
        Self {
            frame: Some(frame),
            queues: Default::default(),
        }
    }

    /// The queues of `frame`, emptied when it is not the frame they were of: replayed
    /// instances come frame by frame.
    pub(super) fn at_frame(&mut self, frame: usize) -> &mut Self {
        if self.frame != Some(frame) {
            *self = Self::new(frame);
        }
        self
    }
}

/// `reply` of the peer `p` at `frame` as it travels.
fn reply_msg(p: &PeerReplies, reply: &Reply, frame: usize) -> ReplyMsg {
    let (cost, entropy) = reply.clone().into_parts();
    ReplyMsg {
        peer: p.slot as u32,
        at: frame_id(frame),
        pose: p.pose.into(),
        cost,
        entropy,
    }
}

/// The bytes `p`'s reply at `frame` takes on the wire, as the runtime encodes it.
pub(super) fn reply_wire_bytes(p: &PeerReplies, frame: usize, encoding: ReplyEncoding) -> u64 {
    encoding
        .encode(&reply_msg(p, &p.forecast.footprint, frame))
        .len() as u64
}

/// One reply in fusion order, and the slot of the vehicle that gave it.
#[derive(Clone, Copy)]
pub struct Contribution<'a> {
    pub slot: usize,
    pub reply: &'a Reply,
}

impl Borrow<Reply> for Contribution<'_> {
    fn borrow(&self) -> &Reply {
        self.reply
    }
}

impl Exchange {
    /// How many peers an ego hears when the first `size` slots communicate.
    pub fn heard(&self, size: usize) -> usize {
        self.peers.partition_point(|p| p.slot < size)
    }

    /// Of the first `heard` peers, those whose reply arrived.
    pub fn arrived(&self, heard: usize) -> usize {
        self.peers.iter().take(heard).filter(|p| p.arrived).count()
    }

    /// What `planner` fuses when the ego hears the first `heard` peers: its own map first, then
    /// the replies of those peers that arrived, by slot. Empty for keep speed, which fuses
    /// nothing.
    pub fn contributions(&self, planner: Planner, heard: usize) -> Vec<Contribution<'_>> {
        let own = |reply| Contribution {
            slot: self.slot,
            reply,
        };
        let peers = self.peers.iter().take(heard).filter(|p| p.arrived);
        let mode = planner.exclusion();
        let mut out = Vec::with_capacity(heard + 1);
        match planner {
            Planner::KeepSpeed => {}
            Planner::EgoOnly => out.push(own(self.own.get(mode))),
            Planner::PerfectForecast => {
                out.push(own(&self.own_perfect));
                out.extend(peers.map(|p| Contribution {
                    slot: p.slot,
                    reply: &p.perfect,
                }));
            }
            _ => {
                out.push(own(self.own.get(mode)));
                out.extend(peers.map(|p| Contribution {
                    slot: p.slot,
                    reply: p.forecast.get(mode),
                }));
            }
        }
        out
    }
}

impl Engine {
    /// Stage 3: the ego at `slot` (`own`, at world pose `ego` as its query says) samples its own
    /// maps, and every other contributor in radio range answers in both self-exclusion modes
    /// and from its perfect maps: those of the replies that `wanted` says, the rest
    /// [`not_computed`].
    #[allow(clippy::too_many_arguments)]
    pub(super) fn exchange(
        &self,
        dict: &Dictionary,
        slot: usize,
        ego: &Pose2,
        own: &Contributor,
        contributors: &[Option<Contributor>],
        responder: &mut Responder,
        wanted: Wanted,
    ) -> Exchange {
        let cfg = &self.vehicle_cfg;
        let new_reply = || Reply::new(dict.candidates(), dict.waypoints_per_candidate());
        let sampled = |wants: bool, maps: &Maps| {
            if !wants {
                return not_computed();
            }
            let mut reply = new_reply();
            sample_reply(dict, ego, ego, maps, &mut reply);
            reply
        };
        let own_replies = PerExclusion {
            footprint: sampled(wanted.own_forecast(Exclusion::Footprint), own.maps.own),
            off: sampled(wanted.own_forecast(Exclusion::Off), own.maps.served),
        };
        let own_perfect = if wanted.perfect() {
            sampled(true, own.perfect_own())
        } else {
            not_computed()
        };
        let mut answer = |wants: bool, peer: &Pose2, maps: &Maps, exclusion: &SelfExclusion| {
            if !wants {
                return not_computed();
            }
            let mut reply = new_reply();
            responder.reply(dict, ego, peer, maps, exclusion, &mut reply);
            reply
        };
        let mut peers = Vec::new();
        for (j, c) in contributors.iter().enumerate() {
            let Some(c) = c
                .as_ref()
                .filter(|c| wanted.peers() && j != slot && cfg.in_range(ego, &c.maps.pose))
            else {
                continue;
            };
            let peer = &c.maps.pose;
            let off = wanted.peers_without_exclusion();
            let perfect = if wanted.perfect() {
                answer(true, peer, c.perfect_served(), &cfg.planner.exclusion)
            } else {
                not_computed()
            };
            peers.push(PeerReplies {
                slot: j,
                pose: *peer,
                arrived: true,
                forecast: PerExclusion {
                    footprint: answer(true, peer, c.maps.served, &cfg.planner.exclusion),
                    off: answer(off, peer, c.maps.served, &SelfExclusion::Off),
                },
                perfect,
            });
        }
        Exchange {
            slot,
            ego_pose: *ego,
            dictionary: dict.id(),
            own: own_replies,
            own_perfect,
            peers,
        }
    }

    /// Which of the exchange's replies the link delivers by the deadline: the runtime's rules
    /// ([`delivery::fate`], [`SendQueue`]), keyed by the episode's seed, the frame and the two
    /// slots, each peer's queue (`budget`) holding what it has sent this frame to egos of
    /// smaller slots, as the in-process run answers them. Applied after the exchange (and
    /// after a cache replay), since the link does not change what a peer answers, only whether
    /// it arrives. The egos before this one in slot order are in every run this ego is in (the
    /// communicating sets are prefixes), so the queue is the same at every n_com.
    pub(super) fn apply_link(&self, exchange: &mut Exchange, seed: u64, budget: &mut SendBudget) {
        let cfg = &self.vehicle_cfg;
        let frame = budget.frame.unwrap_or_default();
        let receipt = cfg.receipt();
        // Without a budget the queue never drops: skip encoding replies to learn their size.
        let counts_bytes = SendQueue::counts_bytes(&cfg.link);
        for p in &mut exchange.peers {
            let key = LinkKey {
                seed,
                frame: frame as u32,
                ego: exchange.slot as u32,
                peer: p.slot as u32,
            };
            let fate = delivery::fate(&cfg.link, cfg.radio_range, key, &exchange.ego_pose, &p.pose);
            let queue = budget.queues.entry(p.slot).or_default();
            let delivery = queue.deliver(&cfg.link, fate);
            if delivery.is_sent() && counts_bytes {
                queue.push(reply_wire_bytes(p, frame, receipt.encoding));
            }
            p.arrived = delivery.arrives();
        }
    }

    /// What the fusion takes, as the ego's node receives it ([`mate_exchange::Receipt`]): every peer
    /// through the run's encoding (`--reply-encoding`), then widened by the pose uncertainty
    /// the fusion knows. The exchange itself when the receipt keeps the values (f32 replies,
    /// exact poses or `--plain-pose-fusion`); otherwise a copy, because the exchange as
    /// answered is what the observers (the cache above all) keep: a run with another encoding
    /// or fusion replays it. Adds the arrived replies at `frame` and their bytes to `tally`.
    pub(super) fn as_received<'e>(
        &self,
        exchange: &'e Exchange,
        frame: usize,
        tally: &mut ReplyTally,
    ) -> Result<std::borrow::Cow<'e, Exchange>, EngineError> {
        let receipt = self.vehicle_cfg.receipt();
        if receipt.keeps_values() {
            for p in exchange.peers.iter().filter(|p| p.arrived) {
                tally.add(reply_wire_bytes(p, frame, receipt.encoding));
            }
            return Ok(std::borrow::Cow::Borrowed(exchange));
        }
        let mut exchange = exchange.clone();
        let dict = self.set.get(exchange.dictionary)?;
        let ego = exchange.ego_pose;
        for p in &mut exchange.peers {
            let msg = |reply: &Reply| reply_msg(p, reply, frame);
            let take_in = |r: ReplyMsg| receipt.take_in(r, dict, &ego);
            // The forecast with footprint exclusion is what travels (and what the tally
            // counts); the others are what it would have been in the ablations.
            // What this process encoded decodes; a failure would be a bug.
            let Received { reply, bytes } = receipt.through_wire(&msg(&p.forecast.footprint))?;
            let footprint = take_in(reply)?;
            let as_ablation = |reply: &Reply| -> Result<Reply, EngineError> {
                if reply.candidates() == 0 {
                    return Ok(not_computed());
                }
                Ok(take_in(receipt.values_through_wire(msg(reply))?)?)
            };
            let (off, perfect) = (as_ablation(&p.forecast.off)?, as_ablation(&p.perfect)?);
            (p.forecast.footprint, p.forecast.off, p.perfect) = (footprint, off, perfect);
            if p.arrived {
                tally.add(bytes);
            }
        }
        Ok(std::borrow::Cow::Owned(exchange))
    }
}
