//! Checkpoints: the whole dynamic state of a [`Simulation`] at a step boundary, so that a run
//! continued from it produces exactly the bytes of a run that was never interrupted.
//!
//! What is saved is everything the next step reads and that the specification does not fix:
//! time and step counter, every particle's position, velocity, angular velocity, force and
//! torque (the first half kick reads the last forces), which particles are alive, the clumps'
//! rigid-body states, the neighbour lists with their contact and rolling history (the pair list
//! itself, not just the touching pairs, so the next rebuild happens at the same step), the
//! positions at the last rebuild, the walls' mounts, the jam events, the counters, and the
//! storage order (each slot's particle id and the step it was last renewed). The
//! static part (materials, walls, time step, the clumps' body frames) is rebuilt from the same
//! [`SimulationSpec`](super::SimulationSpec), so a checkpoint is only valid with the spec that
//! made it: the caller keys it by the job (the pipeline's cache key, a hash of the scenario
//! file) and [`decode`] refuses a checkpoint written by another engine build.
//!
//! The file is a postcard encoding (a compact serde binary format; f64 as its 8 bytes, so the
//! round trip is exact) of an envelope: a format tag, the engine fingerprint, the SHA-256 of the
//! payload and the payload, which holds the engine state and an opaque block for the caller
//! (a scenario's own progress: samples taken, the contact-angle histogram, output file lengths).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::V3;
use super::contact::History;
use super::neighbor::Csr;
use super::walls::{JamEvent, MountState};

/// The engine fingerprint (SHA-256 of `src/dem`, `src/scenario` and `src/analysis`, computed by
/// `build.rs`): a checkpoint is continued only by the engine that wrote it.
pub const ENGINE_FINGERPRINT: &str = env!("RAKEDEM_ENGINE_FINGERPRINT");

/// Format tag of the envelope; bumped when the layout changes.
const FORMAT: &str = "rakedem-checkpoint-2";

/// A clump's dynamic state (its frame and mass come from the spec).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct BodyState {
    pub x: V3,
    pub v: V3,
    pub q: nalgebra::UnitQuaternion<f64>,
    pub l: V3,
    pub force: V3,
    pub torque: V3,
    pub alive: bool,
}

/// The dynamic state of a simulation (see the module doc). SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngineState {
    pub(crate) time: f64,
    pub(crate) step: u64,
    pub(crate) pos: Vec<V3>,
    pub(crate) vel: Vec<V3>,
    pub(crate) omega: Vec<V3>,
    pub(crate) force: Vec<V3>,
    pub(crate) torque: Vec<V3>,
    pub(crate) alive: Vec<bool>,
    pub(crate) bodies: Vec<BodyState>,
    pub(crate) pairs: Csr,
    pub(crate) pair_hist: Vec<History>,
    pub(crate) pair_roll: Vec<[f64; 3]>,
    pub(crate) walls: Csr,
    pub(crate) wall_hist: Vec<History>,
    pub(crate) wall_roll: Vec<[f64; 3]>,
    pub(crate) ref_pos: Vec<V3>,
    pub(crate) ref_wall_shift: Vec<V3>,
    pub(crate) rebuilds: u64,
    pub(crate) removed: usize,
    pub(crate) lost: usize,
    pub(crate) max_overlap_ratio: f64,
    pub(crate) worst: usize,
    pub(crate) mounts: Vec<MountState>,
    pub(crate) jams: Vec<JamEvent>,
    /// The particle id in each slot (the arrays above are in slot order), and the step of the
    /// last renumbering (`simulation::order`).
    pub(crate) id_of: Vec<u32>,
    pub(crate) sorted_at: u64,
}

impl EngineState {
    /// Time [s] of the state.
    pub fn time(&self) -> f64 {
        self.time
    }
    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
}

/// Why a checkpoint cannot be continued.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("not a rakedem checkpoint, or a damaged one ({0})")]
    Damaged(String),
    #[error(
        "written by another engine (fingerprint {found:.16}…, this engine {ours:.16}…): the \
         physics may differ, so it cannot be continued; start the run again without resuming"
    )]
    OtherEngine { found: String, ours: String },
    #[error("checkpoint format `{0}` is not `{FORMAT}`")]
    Format(String),
}

#[derive(Serialize, Deserialize)]
struct Envelope {
    format: String,
    engine: String,
    sha256: Vec<u8>,
    payload: Vec<u8>,
}

#[derive(Serialize, Deserialize)]
struct Payload {
    state: EngineState,
    caller: Vec<u8>,
}

/// Encodes a state and the caller's block into checkpoint bytes.
pub fn encode(state: &EngineState, caller: &[u8]) -> Vec<u8> {
    let payload = postcard::to_stdvec(&Payload {
        state: state.clone(),
        caller: caller.to_vec(),
    })
    .expect("an engine state always encodes");
    let env = Envelope {
        format: FORMAT.into(),
        engine: ENGINE_FINGERPRINT.into(),
        sha256: Sha256::digest(&payload).to_vec(),
        payload,
    };
    postcard::to_stdvec(&env).expect("an envelope always encodes")
}

/// Decodes checkpoint bytes: the engine state and the caller's block. Refuses a damaged file,
/// another format and another engine build.
pub fn decode(bytes: &[u8]) -> Result<(EngineState, Vec<u8>), CheckpointError> {
    let env: Envelope =
        postcard::from_bytes(bytes).map_err(|e| CheckpointError::Damaged(e.to_string()))?;
    if env.format != FORMAT {
        return Err(CheckpointError::Format(env.format));
    }
    if env.engine != ENGINE_FINGERPRINT {
        return Err(CheckpointError::OtherEngine {
            found: env.engine,
            ours: ENGINE_FINGERPRINT.into(),
        });
    }
    if Sha256::digest(&env.payload).as_slice() != env.sha256.as_slice() {
        return Err(CheckpointError::Damaged("payload hash mismatch".into()));
    }
    let p: Payload =
        postcard::from_bytes(&env.payload).map_err(|e| CheckpointError::Damaged(e.to_string()))?;
    Ok((p.state, p.caller))
}
