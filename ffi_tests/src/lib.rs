//! Helpers of the C ABI tests (see tests/c_api.rs).
