//! The `empower_msgs` ROS 2 interface package (`msg/`) as Rust structs with
//! their CDR encoding. Field order and names follow the `.msg` files, which
//! are embedded for MCAP schemas; a test checks the two agree.

pub mod cdr;
pub mod convert;

pub use cdr::{Cdr, CdrError, CdrReader, CdrWriter};
pub use ros::{
    DiagnosticArray, DiagnosticStatus, KeyValue, Log, MapMetaData, OccupancyGrid, Point, Pose,
    Quaternion, StdHeader,
};
use serde::{Deserialize, Serialize};

/// A ROS 2 message of this package.
pub trait Message: Cdr + Clone + std::fmt::Debug + PartialEq + Send + 'static {
    /// Type name, e.g. `PolicyWeights`.
    const NAME: &'static str;
    /// Interface package (`empower_msgs`, or a standard one).
    const PACKAGE: &'static str = PACKAGE;
    /// The `.msg` file.
    const MSG_TEXT: &'static str;
    /// Nested types as (ROS name, `.msg` text), in the order rosbag2 lists them.
    const DEPS: &'static [(&'static str, &'static str)];
    /// Whether the message starts with a [`MsgHeader`].
    const HAS_HEADER: bool = false;

    /// The run header (every `empower_msgs` message starts with one; the
    /// standard messages have none).
    fn header(&self) -> Option<&MsgHeader> {
        None
    }
    fn header_mut(&mut self) -> Option<&mut MsgHeader> {
        None
    }
    /// Sets the publication time (of a standard header, where there is one).
    fn set_stamp(&mut self, stamp: Time) {
        if let Some(h) = self.header_mut() {
            h.stamp = stamp;
        }
    }

    /// CDR bytes, encapsulation header included.
    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write(&mut w);
        w.into_bytes()
    }

    /// The size of [`Self::encode`]'s output, without encoding.
    fn encoded_len(&self) -> usize {
        let mut w = CdrWriter::counter();
        self.write(&mut w);
        w.len()
    }

    /// Encodes into `buf`, which must be [`Self::encoded_len`] bytes long
    /// (a loaned shared-memory sample: the message is written once, in
    /// place). Every byte of `buf` is written; bytes past the message (if
    /// `buf` is longer) are zeroed. Returns whether it fitted exactly.
    fn encode_into(&self, buf: &mut [std::mem::MaybeUninit<u8>]) -> bool {
        let mut w = CdrWriter::into_slice(buf);
        self.write(&mut w);
        let n = w.len();
        if n < buf.len() {
            buf[n..].fill(std::mem::MaybeUninit::new(0));
        }
        n == buf.len()
    }

    /// Decodes and checks that nothing is left over.
    fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes, Self::NAME)?;
        let m = Self::read(&mut r)?;
        r.finish()?;
        Ok(m)
    }

    /// `empower_msgs/msg/<Name>` (rosbag2, MCAP schema name).
    fn ros_type() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// `empower_msgs::msg::dds_::<Name>_` (the DDS type name).
    fn dds_type() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }

    /// The `ros2msg` schema text as rosbag2 writes it: the message, then
    /// each dependency after a separator line and `MSG: <type>`.
    fn schema_text() -> String {
        let mut s = Self::MSG_TEXT.to_string();
        for (name, text) in Self::DEPS {
            s.push_str(&format!("\n{}\nMSG: {name}\n{text}", "=".repeat(80)));
        }
        s
    }
}

pub const PACKAGE: &str = "empower_msgs";

/// `builtin_interfaces/Time`.
pub const TIME_MSG: &str = "# Time since the Unix epoch.\nint32 sec\nuint32 nanosec\n";
const HEADER_DEP: (&str, &str) = (
    "empower_msgs/MsgHeader",
    include_str!("../../msg/msg/MsgHeader.msg"),
);
const TIME_DEP: (&str, &str) = ("builtin_interfaces/Time", TIME_MSG);
const SHAPE_DEP: (&str, &str) = (
    "empower_msgs/LayerShape",
    include_str!("../../msg/msg/LayerShape.msg"),
);

/// Defines a message struct, its CDR impl and (optionally) `Message`.
macro_rules! cdr_struct {
    ($(#[$m:meta])* $name:ident { $($(#[$fm:meta])* $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
        pub struct $name {
            $($(#[$fm])* pub $field: $ty,)*
        }

        impl Cdr for $name {
            fn write(&self, w: &mut CdrWriter) {
                $(self.$field.write(w);)*
            }
            fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
                Ok($name {
                    $($field: {
                        r.field = stringify!($field);
                        <$ty>::read(r)?
                    },)*
                })
            }
        }
    };
}

macro_rules! message {
    ($name:ident, $file:literal, [$($dep:expr),*]) => {
        impl Message for $name {
            const NAME: &'static str = stringify!($name);
            const MSG_TEXT: &'static str = include_str!(concat!("../../msg/msg/", $file));
            const DEPS: &'static [(&'static str, &'static str)] = &[$($dep),*];
            const HAS_HEADER: bool = true;
            fn header(&self) -> Option<&MsgHeader> {
                Some(&self.header)
            }
            fn header_mut(&mut self) -> Option<&mut MsgHeader> {
                Some(&mut self.header)
            }
        }
    };
}

pub mod lifecycle;
pub mod parameters;
pub mod ros;

cdr_struct!(
    /// `builtin_interfaces/Time`.
    Time { sec: i32, nanosec: u32 }
);

impl Time {
    pub fn now() -> Time {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Time {
            sec: d.as_secs() as i32,
            nanosec: d.subsec_nanos(),
        }
    }
    pub fn nanos(&self) -> u64 {
        (self.sec.max(0) as u64) * 1_000_000_000 + self.nanosec as u64
    }
}

cdr_struct!(
    /// `empower_msgs/MsgHeader`: stamp and frame id (as `std_msgs/Header`),
    /// run id, publisher, sequence number.
    MsgHeader { stamp: Time, frame_id: String, run_id: String, publisher: String, seq: u64 }
);

cdr_struct!(
    /// `empower_msgs/LayerShape`.
    LayerShape { rows: u32, cols: u32 }
);

cdr_struct!(
    /// `empower_msgs/GridMap`.
    GridMap {
        header: MsgHeader,
        name: String,
        rows: u32,
        cols: u32,
        walls: Vec<u8>,
        slip: f64,
        start_row: i32,
        start_col: i32,
    }
);
message!(GridMap, "GridMap.msg", [HEADER_DEP, TIME_DEP]);

cdr_struct!(
    /// `empower_msgs/EmpowermentMap`.
    EmpowermentMap {
        header: MsgHeader,
        map_name: String,
        slip: f64,
        units: String,
        kind: u8,
        horizon: u32,
        discount: f64,
        cell_rows: Vec<u32>,
        cell_cols: Vec<u32>,
        values: Vec<f64>,
        lower: Vec<f64>,
        upper: Vec<f64>,
        reward: Vec<f64>,
    }
);
message!(EmpowermentMap, "EmpowermentMap.msg", [HEADER_DEP, TIME_DEP]);

impl EmpowermentMap {
    pub const KIND_N_STEP: u8 = 0;
    pub const KIND_DISCOUNTED: u8 = 1;
}

cdr_struct!(
    /// `empower_msgs/TransitionBatch`: time-major experience of one worker.
    TransitionBatch {
        header: MsgHeader,
        worker_id: u32,
        policy_version: u64,
        env_steps: u64,
        phase: String,
        num_envs: u32,
        steps: u32,
        reward_kind: u8,
        states: Vec<u32>,
        goals: Vec<i32>,
        actions: Vec<u8>,
        rewards: Vec<f32>,
        dones: Vec<bool>,
        next_states: Vec<u32>,
        last_states: Vec<u32>,
        last_goals: Vec<i32>,
        episode_returns: Vec<f64>,
        behaviour_log_probs: Vec<f32>,
    }
);
message!(
    TransitionBatch,
    "TransitionBatch.msg",
    [HEADER_DEP, TIME_DEP]
);

impl TransitionBatch {
    pub const REWARD_RAW: u8 = 0;
    pub const REWARD_INTRINSIC: u8 = 1;
    pub const REWARD_EXTRINSIC: u8 = 2;

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// `empower_msgs/PolicyWeights`: flat parameters with their shapes, in
/// float32 (`data`) or half precision (`data_f16`). Its CDR is written by
/// hand only to read bags recorded before `data_f16` (appended) existed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PolicyWeights {
    pub header: MsgHeader,
    pub policy_version: u64,
    pub env_steps: u64,
    pub phase_env_steps: u64,
    pub algorithm: String,
    pub phase: String,
    pub evaluate: bool,
    pub layout: String,
    pub shapes: Vec<LayerShape>,
    pub data: Vec<f32>,
    pub checksum: u64,
    pub data_f16: Vec<u16>,
}

impl Cdr for PolicyWeights {
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.policy_version.write(w);
        self.env_steps.write(w);
        self.phase_env_steps.write(w);
        self.algorithm.write(w);
        self.phase.write(w);
        self.evaluate.write(w);
        self.layout.write(w);
        self.shapes.write(w);
        self.data.write(w);
        self.checksum.write(w);
        self.data_f16.write(w);
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        let h = WeightsHead::read(r)?;
        r.field = "shapes";
        let shapes = Vec::<LayerShape>::read(r)?;
        r.field = "data";
        let data = Vec::<f32>::read(r)?;
        r.field = "checksum";
        let checksum = u64::read(r)?;
        let data_f16 = read_data_f16(r)?;
        let mut w = PolicyWeights::from_head(h, shapes, data, checksum);
        w.data_f16 = data_f16;
        Ok(w)
    }
}

/// `PolicyWeights.data_f16`, the last field: absent from bags recorded
/// before it was appended, read then as empty.
fn read_data_f16(r: &mut CdrReader) -> Result<Vec<u16>, CdrError> {
    r.field = "data_f16";
    match r.at_end() {
        true => Ok(Vec::new()),
        false => Vec::<u16>::read(r),
    }
}

/// Values and the precision they travelled in ([`acted_values`]).
pub(crate) type ActedValues<'a> = (std::borrow::Cow<'a, [f32]>, crate::nn::Precision);

/// The float32 values a receiver of a weights message acts on, and how they
/// travelled: `data`, or `data_f16` widened (`data` then empty). Both
/// carrying values is an error, holding their lengths.
pub(crate) fn acted_values<'a>(
    data: std::borrow::Cow<'a, [f32]>,
    half: &[u16],
) -> Result<ActedValues<'a>, (usize, usize)> {
    use crate::nn::{precision::widen, Precision};
    match (data.is_empty(), half.is_empty()) {
        (_, true) => Ok((data, Precision::F32)),
        (true, false) => Ok((std::borrow::Cow::Owned(widen(half)), Precision::F16)),
        (false, false) => Err((data.len(), half.len())),
    }
}

impl PolicyWeights {
    /// The message of this head with float32 values (`data_f16` empty).
    pub fn from_head(
        h: WeightsHead,
        shapes: Vec<LayerShape>,
        data: Vec<f32>,
        checksum: u64,
    ) -> PolicyWeights {
        PolicyWeights {
            header: h.header,
            policy_version: h.policy_version,
            env_steps: h.env_steps,
            phase_env_steps: h.phase_env_steps,
            algorithm: h.algorithm,
            phase: h.phase,
            evaluate: h.evaluate,
            layout: h.layout,
            shapes,
            data,
            checksum,
            data_f16: Vec::new(),
        }
    }
}
message!(
    PolicyWeights,
    "PolicyWeights.msg",
    [HEADER_DEP, TIME_DEP, SHAPE_DEP]
);

cdr_struct!(
    /// `empower_msgs/PolicyRows`: the policy's per-state rows a worker
    /// computed while acting, for the learner to take instead of
    /// recomputing them.
    PolicyRows {
        header: MsgHeader,
        worker_id: u32,
        policy_version: u64,
        phase: String,
        row_len: u32,
        states: Vec<u32>,
        rows: Vec<f32>,
    }
);
message!(PolicyRows, "PolicyRows.msg", [HEADER_DEP, TIME_DEP]);

cdr_struct!(
    /// `empower_msgs/EvalResult`.
    EvalResult {
        header: MsgHeader,
        policy_version: u64,
        env_steps: u64,
        phase_env_steps: u64,
        phase: String,
        episodes: u32,
        mean_return: f64,
        optimal_return: f64,
        fraction_of_optimal: f64,
        success_rate: f64,
        episode_length: f64,
    }
);
message!(EvalResult, "EvalResult.msg", [HEADER_DEP, TIME_DEP]);

cdr_struct!(
    /// `empower_msgs/TrainStats`.
    TrainStats {
        header: MsgHeader,
        policy_version: u64,
        env_steps: u64,
        phase_env_steps: u64,
        phase: String,
        transitions: u32,
        policy_loss: f32,
        value_loss: f32,
        entropy: f32,
        sps: f64,
        episodic_return: f64,
        batch_workers: Vec<u32>,
        batch_env_steps: Vec<u64>,
        batch_versions: Vec<u64>,
    }
);
message!(TrainStats, "TrainStats.msg", [HEADER_DEP, TIME_DEP]);

/// Every message type: (ROS type, schema text) for recorders and `bag`.
pub fn all_schemas() -> Vec<(String, String)> {
    fn one<M: Message>() -> (String, String) {
        (M::ros_type(), M::schema_text())
    }
    vec![
        one::<GridMap>(),
        one::<EmpowermentMap>(),
        one::<TransitionBatch>(),
        one::<PolicyWeights>(),
        one::<EvalResult>(),
        one::<TrainStats>(),
        one::<DiagnosticArray>(),
        one::<OccupancyGrid>(),
    ]
}

cdr_struct!(
    /// The leading fields of a PolicyWeights message, read without decoding
    /// (or copying) its arrays.
    WeightsHead {
        header: MsgHeader,
        policy_version: u64,
        env_steps: u64,
        phase_env_steps: u64,
        algorithm: String,
        phase: String,
        evaluate: bool,
        /// How `data` lays out the tensors ([`crate::nn::Layout`]'s names).
        layout: String,
    }
);

/// A PolicyWeights read in place: the flat data is borrowed from the
/// message's bytes (a shared-memory sample on iceoryx2) instead of copied,
/// wherever it is 4-byte aligned there (it always is in a CDR buffer that
/// starts aligned).
#[derive(Debug, Clone, PartialEq)]
pub struct WeightsView<'a> {
    pub head: WeightsHead,
    pub shapes: Vec<LayerShape>,
    /// The values (half-precision ones widened: see `precision`).
    pub data: std::borrow::Cow<'a, [f32]>,
    pub checksum: u64,
    /// How the values travelled: `data` or `data_f16`.
    pub precision: crate::nn::Precision,
}

impl<'a> WeightsView<'a> {
    pub fn parse(bytes: &'a [u8]) -> Result<WeightsView<'a>, CdrError> {
        let mut r = CdrReader::new(bytes, "PolicyWeights")?;
        let field = |r: &mut CdrReader<'a>, f: &'static str| r.field = f;
        let head = WeightsHead::read(&mut r)?;
        field(&mut r, "shapes");
        let shapes = Vec::<LayerShape>::read(&mut r)?;
        field(&mut r, "data");
        let n = r.get_len(4)?;
        let data = if n == 0 {
            std::borrow::Cow::Borrowed(&[][..])
        } else {
            let b = r.take_aligned(4, n * 4)?;
            if cfg!(target_endian = "little") && (b.as_ptr() as usize).is_multiple_of(4) {
                // SAFETY: `b` is n·4 bytes, 4-byte aligned, and every bit
                // pattern is an f32; on a little-endian host these are the
                // wire values. The borrow ties the slice to `bytes`.
                std::borrow::Cow::Borrowed(unsafe {
                    std::slice::from_raw_parts(b.as_ptr().cast::<f32>(), n)
                })
            } else {
                std::borrow::Cow::Owned(
                    b.chunks_exact(4)
                        .map(|c| f32::from_le_bytes(c.try_into().expect("chunk of 4")))
                        .collect(),
                )
            }
        };
        field(&mut r, "checksum");
        let checksum = u64::read(&mut r)?;
        let half = read_data_f16(&mut r)?;
        r.finish()?;
        let (data, precision) = acted_values(data, &half).map_err(|(d, h)| {
            r.invalid(format!(
                "data ({d} values) and data_f16 ({h}) both carry values (expected one of them)"
            ))
        })?;
        Ok(WeightsView {
            head,
            shapes,
            data,
            checksum,
            precision,
        })
    }
}

impl WeightsHead {
    pub fn peek(bytes: &[u8]) -> Option<WeightsHead> {
        let mut r = CdrReader::new(bytes, "PolicyWeights").ok()?;
        WeightsHead::read(&mut r).ok()
    }
}
