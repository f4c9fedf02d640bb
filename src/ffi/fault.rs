//! Why a call failed: every error of the Rust API mapped to its status and details (`tpcn_error_info`).

use super::types::TpcnErrorInfo;
use super::TpcnStatus;
use crate::blob::{self, ModelError, TensorFault};
use crate::error::{Error, Resource};
use crate::scene::SceneError;

pub(super) fn scene_info(e: &SceneError) -> TpcnErrorInfo {
    use TpcnStatus as S;
    let i = |v: usize| v as i64;
    let mut info = match *e {
        SceneError::NonFinite { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneNonFinite) }
        }
        SceneError::CoordinateOutOfRange { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneCoordinateOutOfRange) }
        }
        SceneError::TooFast { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneTooFast) }
        }
        SceneError::DuplicateTrack { first, second, .. } => {
            TpcnErrorInfo { instance: i(second), value: i(first), ..TpcnErrorInfo::new(S::SceneDuplicateTrack) }
        }
        SceneError::FrameOutOfRange { instance, point, frame } => TpcnErrorInfo {
            instance: i(instance),
            point: i(point),
            frame: frame as i64,
            ..TpcnErrorInfo::new(S::SceneFrameOutOfRange)
        },
        SceneError::FrameOutOfOrder { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneFrameOutOfOrder) }
        }
        SceneError::FrameDuplicated { instance, point } => {
            TpcnErrorInfo { instance: i(instance), point: i(point), ..TpcnErrorInfo::new(S::SceneFrameDuplicated) }
        }
        SceneError::EmptyInstance { instance } => {
            TpcnErrorInfo { instance: i(instance), ..TpcnErrorInfo::new(S::SceneEmptyInstance) }
        }
        SceneError::NoTarget => TpcnErrorInfo::new(S::SceneNoTarget),
        SceneError::TwoTargets { first, second } => {
            TpcnErrorInfo { instance: i(second), value: i(first), ..TpcnErrorInfo::new(S::SceneTwoTargets) }
        }
        SceneError::TargetNotObservedNow { instance } => {
            TpcnErrorInfo { instance: i(instance), ..TpcnErrorInfo::new(S::SceneTargetNotObservedNow) }
        }
        SceneError::TooManyInstances { instance, capacity } => {
            TpcnErrorInfo { instance: i(instance), limit: i(capacity), ..TpcnErrorInfo::new(S::SceneTooManyInstances) }
        }
        SceneError::TooManyPoints { instance, point, capacity } => TpcnErrorInfo {
            instance: i(instance),
            point: i(point),
            limit: i(capacity),
            ..TpcnErrorInfo::new(S::SceneTooManyPoints)
        },
    };
    info = info.with_message(format_args!("scene: {e}"));
    info
}

pub(super) fn engine_info(e: &Error) -> TpcnErrorInfo {
    use TpcnStatus as S;
    match e {
        Error::Scene(s) => scene_info(s),
        Error::Model(m) => model_info(m),
        Error::Capacity { resource, capacity, needed } => {
            let status = match resource {
                Resource::Points => S::CapacityPoints,
                Resource::Instances => S::CapacityInstances,
                Resource::Voxels => S::CapacityVoxels,
                Resource::Agents => S::CapacityAgents,
                Resource::Nsample => S::CapacityNsample,
                Resource::Width => S::CapacityWidth,
                Resource::HeadWidth => S::CapacityHeadWidth,
                // only the int8 kinds report it, and only for a float model
                Resource::Precision => S::ModelPrecision,
                Resource::ActivationBits => S::ModelActivationBits,
            };
            TpcnErrorInfo { limit: *capacity as i64, value: *needed as i64, ..TpcnErrorInfo::new(status) }
                .with_message(format_args!("{e}"))
        }
    }
}

pub(super) fn model_info(e: &ModelError) -> TpcnErrorInfo {
    use TpcnStatus as S;
    let info = match *e {
        ModelError::TooShort { len } => {
            TpcnErrorInfo { limit: blob::HEADER_LEN as i64, value: len as i64, ..TpcnErrorInfo::new(S::ModelTooShort) }
        }
        ModelError::BadMagic => TpcnErrorInfo::new(S::ModelBadMagic),
        ModelError::Version { found } => TpcnErrorInfo {
            limit: blob::FORMAT_VERSION as i64,
            value: found as i64,
            ..TpcnErrorInfo::new(S::ModelVersion)
        },
        ModelError::Length { header, actual } => {
            TpcnErrorInfo { limit: header as i64, value: actual as i64, ..TpcnErrorInfo::new(S::ModelLength) }
        }
        ModelError::Checksum { stored, computed } => {
            TpcnErrorInfo { limit: stored as i64, value: computed as i64, ..TpcnErrorInfo::new(S::ModelChecksum) }
        }
        ModelError::Config(_) => TpcnErrorInfo::new(S::ModelConfig),
        ModelError::Table => TpcnErrorInfo::new(S::ModelTable),
        ModelError::Padding { offset } => TpcnErrorInfo { value: offset as i64, ..TpcnErrorInfo::new(S::ModelPadding) },
        ModelError::Tensor { id, fault } => {
            let (status, value) = match fault {
                TensorFault::Unknown => (S::ModelTensorUnknown, -1),
                TensorFault::Duplicate => (S::ModelTensorDuplicate, -1),
                TensorFault::Missing => (S::ModelTensorMissing, -1),
                TensorFault::DType(code) => (S::ModelTensorDtype, code as i64),
                TensorFault::Shape => (S::ModelTensorShape, -1),
                TensorFault::Misaligned => (S::ModelTensorMisaligned, -1),
                TensorFault::OutOfBounds => (S::ModelTensorOutOfBounds, -1),
                TensorFault::Length => (S::ModelTensorLength, -1),
                TensorFault::Reserved => (S::ModelTensorReserved, -1),
                TensorFault::NonFinite => (S::ModelTensorNonFinite, -1),
                TensorFault::QuantRecord => (S::ModelTensorQuant, -1),
            };
            TpcnErrorInfo { tensor: id.0 as i64, value, ..TpcnErrorInfo::new(status) }
        }
    };
    info.with_message(format_args!("{e}"))
}

/// Why a call failed: small enough to pass around, turned into a `TpcnErrorInfo` once, when it is recorded.
/// `Arg`: a pointer argument is NULL, misaligned or too long an array (`status`); `name` is the argument as the
/// header spells it, `align` its type's alignment.
#[derive(Clone, Copy, Debug)]
pub(super) enum Fault {
    Status(TpcnStatus),
    Scene(SceneError),
    Engine(Error),
    Model(ModelError),
    LengthSum {
        sum: u64,
        n_points: usize,
    },
    Kind {
        instance: usize,
        kind: u32,
    },
    Index {
        index: usize,
        len: usize,
    },
    Arg {
        status: TpcnStatus,
        name: &'static str,
        align: usize,
    },
    /// An engine kind that is none of `TPCN_ENGINE_*`.
    EngineKind {
        kind: u32,
    },
    /// A float model for an int8 kind.
    Precision {
        kind: u32,
    },
}

/// The C name of an engine kind, for messages.
pub(super) fn kind_name(kind: u32) -> &'static str {
    match kind {
        super::TPCN_ENGINE_ANY => "TPCN_ENGINE_ANY",
        super::TPCN_ENGINE_INT8 => "TPCN_ENGINE_INT8",
        super::TPCN_ENGINE_INT8_SMALL => "TPCN_ENGINE_INT8_SMALL",
        _ => "an unknown engine kind",
    }
}

impl Fault {
    pub(super) fn info(&self) -> TpcnErrorInfo {
        match *self {
            Fault::Status(s) => TpcnErrorInfo::new(s),
            Fault::Scene(e) => scene_info(&e),
            Fault::Engine(e) => engine_info(&e),
            Fault::Model(e) => model_info(&e),
            Fault::LengthSum { sum, n_points } => TpcnErrorInfo {
                limit: n_points as i64,
                value: sum as i64,
                ..TpcnErrorInfo::new(TpcnStatus::LengthMismatch)
            }
            .with_message(format_args!("instance lengths sum to {sum}, n_points is {n_points}")),
            Fault::Kind { instance, kind } => TpcnErrorInfo {
                instance: instance as i64,
                value: kind as i64,
                ..TpcnErrorInfo::new(TpcnStatus::InvalidKind)
            }
            .with_message(format_args!("instance {instance}: kind {kind} is not one of TPCN_KIND_*")),
            Fault::Index { index, len } => TpcnErrorInfo {
                limit: len as i64,
                value: index as i64,
                ..TpcnErrorInfo::new(TpcnStatus::IndexOutOfRange)
            }
            .with_message(format_args!("agent index {index}, the prediction has {len} agents")),
            Fault::EngineKind { kind } => {
                TpcnErrorInfo { value: kind as i64, ..TpcnErrorInfo::new(TpcnStatus::InvalidEngineKind) }
                    .with_message(format_args!("engine kind {kind} is not one of TPCN_ENGINE_* (0, 1, 2)"))
            }
            Fault::Precision { kind } => {
                TpcnErrorInfo { value: kind as i64, ..TpcnErrorInfo::new(TpcnStatus::ModelPrecision) }.with_message(
                    format_args!("{} runs int8 models only; this model is a float (f32 or f16) one", kind_name(kind)),
                )
            }
            Fault::Arg { status, name, align } => {
                let info = TpcnErrorInfo::new(status);
                match status {
                    TpcnStatus::NullPointer => info.with_message(format_args!("argument {name} is NULL")),
                    TpcnStatus::Misaligned => {
                        info.with_message(format_args!("argument {name} is not aligned for its type ({align} bytes)"))
                    }
                    TpcnStatus::LengthMismatch => {
                        info.with_message(format_args!("argument {name}: the length is too large to address"))
                    }
                    _ => {
                        info.with_message(format_args!("argument {name}: {}", status.message().trim_end_matches('\0')))
                    }
                }
            }
        }
    }
}

pub(super) fn plain(status: TpcnStatus) -> Fault {
    Fault::Status(status)
}
