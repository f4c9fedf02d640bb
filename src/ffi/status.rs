//! `TpcnStatus`, declared once: `statuses!` turns one table (value, doc, message per status) into the enum, the
//! list [`TpcnStatus::ALL`] and the messages of `tpcn_status_str`. The header's enum is rendered from the same
//! table (`ffi_tests/tests/header.rs`), and a test checks the status table of `docs/C_API.md` against it.

/// Declares `TpcnStatus` from `Variant = value => "message",` rows, each with its doc comment.
macro_rules! statuses {
    (
        $(#[doc = $edoc:literal])*
        pub enum TpcnStatus {
            $( $(#[doc = $doc:literal])* $name:ident = $value:literal => $msg:literal, )*
        }
    ) => {
        $(#[doc = $edoc])*
        #[repr(i32)]
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum TpcnStatus {
            $( $(#[doc = $doc])* $name = $value, )*
        }

        impl TpcnStatus {
            /// Every status, in value order (tests and `tpcn_status_str`).
            pub const ALL: [TpcnStatus; [$($value),*].len()] = [$(TpcnStatus::$name),*];

            /// The enum's doc comment, one line per `///` line (the header renders it).
            pub const DOC: &'static str = concat!($($edoc, "\n"),*);

            /// The static message of `tpcn_status_str`, NUL-terminated.
            pub const fn message(self) -> &'static str {
                match self { $(TpcnStatus::$name => concat!($msg, "\0"),)* }
            }

            /// The Rust name of the variant (the C name is `TPCN_STATUS_` and it in SCREAMING_SNAKE_CASE).
            pub const fn name(self) -> &'static str {
                match self { $(TpcnStatus::$name => stringify!($name),)* }
            }

            /// The variant's doc comment, one line per `///` line.
            pub const fn doc(self) -> &'static str {
                match self { $(TpcnStatus::$name => concat!($($doc, "\n"),*),)* }
            }
        }
    };
}

statuses! {
    /// What a function of the C ABI returns: `TPCN_STATUS_OK` (0) or why it failed. One value per error of the Rust
    /// API (model, scene, capacity) plus the faults of the arguments. Values are stable within an ABI version.
    pub enum TpcnStatus {
        /// Success.
        Ok = 0 => "ok",
        /// A required pointer argument is NULL.
        NullPointer = 1 => "a required pointer argument is NULL",
        /// A pointer is not aligned for its type (engine memory: to `tpcn_engine_align_of(kind)`, 16).
        Misaligned = 2 => "a pointer is not aligned for its type (engine memory: tpcn_engine_align_of(kind))",
        /// The engine memory is smaller than `tpcn_engine_size_of(kind)` (`tpcn_engine_size()` for
        /// `tpcn_engine_init`).
        MemoryTooSmall = 3 => "engine memory is smaller than tpcn_engine_size_of(kind)",
        /// The engine handle does not point to an initialised engine (never initialised, or released).
        NotInitialized = 4 => "not an initialised engine (never initialised, or released)",
        /// An instance kind is not one of `TPCN_KIND_*`.
        InvalidKind = 5 => "instance kind is not one of TPCN_KIND_*",
        /// Array lengths disagree (the instance lengths of a scene do not sum to its point count), or a length is too
        /// large to address.
        LengthMismatch = 6 => "array lengths disagree or are too large",
        /// An index is out of range (agent index >= agent count).
        IndexOutOfRange = 7 => "index out of range",
        /// No prediction to read: none was made yet, or the last `tpcn_predict` failed.
        NoResult = 8 => "no prediction to read (none made, or the last one failed)",
        /// The model blob overlaps the engine memory (initialisation would overwrite it).
        Overlap = 9 => "the model blob overlaps the engine memory",

        /// Model blob: shorter than its fixed header.
        ModelTooShort = 20 => "model blob shorter than its header",
        /// Model blob: the magic bytes are wrong (not a tpcn blob).
        ModelBadMagic = 21 => "not a tpcn model blob (bad magic)",
        /// Model blob: format version not supported by this library.
        ModelVersion = 22 => "model blob format version not supported",
        /// Model blob: length in the header differs from the length given (truncated or trailing bytes).
        ModelLength = 23 => "model blob length differs from its header (truncated or trailing data)",
        /// Model blob: CRC-32 mismatch (corrupted).
        ModelChecksum = 24 => "model blob checksum mismatch (corrupted)",
        /// Model blob: a config value is invalid.
        ModelConfig = 25 => "model blob config value invalid",
        /// Model blob: the tensor table is malformed.
        ModelTable = 26 => "model blob tensor table malformed",
        /// Model blob: a reserved or padding byte is not zero (`tpcn_error_info.value`: its offset).
        ModelPadding = 27 => "model blob reserved or padding byte not zero",
        /// Model blob: a tensor id names no tensor of the config.
        ModelTensorUnknown = 30 => "model blob tensor id unknown",
        /// Model blob: a tensor is listed twice.
        ModelTensorDuplicate = 31 => "model blob tensor listed twice",
        /// Model blob: a tensor is missing.
        ModelTensorMissing = 32 => "model blob tensor missing",
        /// Model blob: a tensor's dtype is unknown or not supported.
        ModelTensorDtype = 33 => "model blob tensor dtype not supported",
        /// Model blob: a tensor's shape is wrong for the config.
        ModelTensorShape = 34 => "model blob tensor shape wrong for the config",
        /// Model blob: a tensor's offset is not aligned.
        ModelTensorMisaligned = 35 => "model blob tensor offset misaligned",
        /// Model blob: a tensor's data lies outside the blob's data section.
        ModelTensorOutOfBounds = 36 => "model blob tensor data out of bounds",
        /// Model blob: a tensor's byte length does not match its shape and dtype.
        ModelTensorLength = 37 => "model blob tensor byte length wrong",
        /// Model blob: a tensor's reserved fields are not zero, or an int8 weight has no quantization record or one
        /// of the wrong length.
        ModelTensorReserved = 38 => "model blob tensor reserved fields not zero",
        /// Model blob: a tensor holds a NaN or infinite value.
        ModelTensorNonFinite = 39 => "model blob tensor value not finite",
        /// Model blob: an int8 weight's quantization record has values out of range (a scale not finite or not
        /// positive, a multiplier negative, a shift outside -31..=31).
        ModelTensorQuant = 40 => "model blob tensor quantization record values out of range",

        /// Scene: a coordinate is NaN or infinite.
        SceneNonFinite = 50 => "scene coordinate not finite",
        /// Scene: a frame outside 0..=19 (agents) or not 0 (lanes).
        SceneFrameOutOfRange = 51 => "scene frame out of range (agents 0..=19, lanes 0)",
        /// Scene: a frame smaller than the previous point's.
        SceneFrameOutOfOrder = 52 => "scene frame earlier than the previous point's",
        /// Scene: a frame equal to the previous point's.
        SceneFrameDuplicated = 53 => "scene frame equal to the previous point's",
        /// Scene: an instance with no point.
        SceneEmptyInstance = 54 => "scene instance has no point",
        /// Scene: no instance is the target.
        SceneNoTarget = 55 => "scene has no target",
        /// Scene: a second target.
        SceneTwoTargets = 56 => "scene has a second target",
        /// Scene: the target has no point at frame 19.
        SceneTargetNotObservedNow = 57 => "scene target not observed at frame 19",
        /// Scene: more instances than the engine kind's scene holds (`TPCN_SCENE_MAX_INSTANCES`,
        /// `TPCN_INT8_SCENE_MAX_INSTANCES`, `TPCN_INT8_SMALL_SCENE_MAX_INSTANCES`; `tpcn_error_info.limit`: the capacity).
        SceneTooManyInstances = 58 => "scene has more instances than the engine kind's scene capacity",
        /// Scene: more points than the engine kind's scene holds (`TPCN_SCENE_MAX_POINTS`,
        /// `TPCN_INT8_SCENE_MAX_POINTS`, `TPCN_INT8_SMALL_SCENE_MAX_POINTS`; `tpcn_error_info.limit`: the capacity).
        SceneTooManyPoints = 59 => "scene has more points than the engine kind's scene capacity",

        /// The engine kind is not one of `TPCN_ENGINE_*` (`tpcn_error_info.value`: the kind given).
        InvalidEngineKind = 60 => "engine kind is not one of TPCN_ENGINE_*",
        /// The model's precision is not one the engine kind runs: the int8 kinds (`TPCN_ENGINE_INT8`,
        /// `TPCN_ENGINE_INT8_SMALL`) run int8 models only (`tpcn_error_info.value`: the kind).
        ModelPrecision = 61 => "model precision not run by this engine kind (the int8 kinds run int8 models only)",
        /// The model's activation bits are more than the engine kind stores: `TPCN_ENGINE_INT8_SMALL` keeps 8-bit
        /// activations (`tpcn_error_info.limit`: 8, `value`: the model's `act_bits`, 12).
        ModelActivationBits = 62 => "model activation bits not run by this engine kind (the small kind runs 8-bit only)",

        /// Engine capacity exceeded: points surviving the crop.
        CapacityPoints = 70 => "engine capacity exceeded: points after the crop",
        /// Engine capacity exceeded: instances surviving the crop.
        CapacityInstances = 71 => "engine capacity exceeded: instances after the crop",
        /// Engine capacity exceeded: distinct voxels of one block.
        CapacityVoxels = 72 => "engine capacity exceeded: voxels of one block",
        /// Engine capacity exceeded: forecast agents.
        CapacityAgents = 73 => "engine capacity exceeded: forecast agents",
        /// Engine capacity exceeded: the model's nsample.
        CapacityNsample = 74 => "engine capacity exceeded: model nsample",
        /// Engine capacity exceeded: the model's widest row.
        CapacityWidth = 75 => "engine capacity exceeded: model row width",
        /// Engine capacity exceeded: the model's head width.
        CapacityHeadWidth = 76 => "engine capacity exceeded: model head width",

        /// Scene: a coordinate beyond `TPCN_MAX_COORDINATE` (`|x|` or `|y|` > 1e7 m).
        SceneCoordinateOutOfRange = 80 => "scene coordinate beyond TPCN_MAX_COORDINATE (1e7 m)",
        /// Scene: an agent's (or the target's) point farther than `TPCN_MAX_STEP` (100 m) per frame of gap from
        /// its previous point.
        SceneTooFast = 81 => "scene agent moves more than TPCN_MAX_STEP (100 m) per frame",
        /// Scene: two agents (target included) with the same track id (`tpcn_error_info.value`: the first one's
        /// instance). Lanes may share ids.
        SceneDuplicateTrack = 82 => "scene has two agents with the same track id",
    }
}

impl TpcnStatus {
    /// The status with this value, if any.
    pub fn from_i32(v: i32) -> Option<TpcnStatus> {
        TpcnStatus::ALL.iter().copied().find(|s| *s as i32 == v)
    }
}

/// The values are strictly increasing, so [`TpcnStatus::ALL`] is in value order and has no duplicate.
const _: () = {
    let mut k = 1;
    while k < TpcnStatus::ALL.len() {
        #[allow(clippy::indexing_slicing)] // const, k < len
        {
            assert!((TpcnStatus::ALL[k - 1] as i32) < (TpcnStatus::ALL[k] as i32));
        }
        k += 1;
    }
};

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::TpcnStatus;
    use std::string::String;
    use std::vec::Vec;

    /// `ModelTensorOutOfBounds` -> `TPCN_STATUS_MODEL_TENSOR_OUT_OF_BOUNDS` (cbindgen's `rename_variants =
    /// "ScreamingSnakeCase"` with `prefix_with_name`).
    fn c_name(s: TpcnStatus) -> String {
        let mut out = String::from("TPCN_STATUS");
        for c in s.name().chars() {
            if c.is_ascii_uppercase() {
                out.push('_');
            }
            out.push(c.to_ascii_uppercase());
        }
        out
    }

    /// The status table of docs/C_API.md lists exactly the library's statuses, in value order, each with its value
    /// and C name.
    #[test]
    fn c_api_md_status_table_matches_the_declaration() {
        let doc = include_str!("../../docs/C_API.md");
        let section = doc.split("\n## Statuses\n").nth(1).expect("docs/C_API.md has a `## Statuses` section");
        let section = section.split("\n## ").next().unwrap();
        let rows: Vec<(String, String)> = section
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| value ") && !l.starts_with("|---"))
            .map(|l| {
                let cells: Vec<&str> = l.split('|').map(str::trim).collect();
                (cells[1].into(), cells[2].trim_matches('`').into())
            })
            .collect();
        let expected: Vec<(String, String)> =
            TpcnStatus::ALL.iter().map(|&s| (std::format!("{}", s as i32), c_name(s))).collect();
        for (k, (row, want)) in rows.iter().zip(&expected).enumerate() {
            assert_eq!(row, want, "docs/C_API.md status row {k}: (value, name) differs from src/ffi/status.rs");
        }
        assert_eq!(
            rows.len(),
            expected.len(),
            "docs/C_API.md lists {} statuses, the library {}",
            rows.len(),
            expected.len()
        );
    }

    #[test]
    fn c_names_follow_cbindgen() {
        assert_eq!(c_name(TpcnStatus::Ok), "TPCN_STATUS_OK");
        assert_eq!(c_name(TpcnStatus::ModelTensorOutOfBounds), "TPCN_STATUS_MODEL_TENSOR_OUT_OF_BOUNDS");
        assert_eq!(TpcnStatus::Ok.message(), "ok\0");
        assert_eq!(TpcnStatus::NullPointer.doc(), " A required pointer argument is NULL.\n");
    }
}
