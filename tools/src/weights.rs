//! f32 weights by tensor id and the blob they make: what `convert` reads from safetensors and `calib` rewrites
//! (equalization, bias correction) before the int8 blob is written.

use std::collections::BTreeMap;

use anyhow::{anyhow, Result};
use tpcn::blob::{self, Precision, TensorSource};
use tpcn::{Config, Model, TensorId};

/// Tensors by id, f32 values.
pub struct Tensors(pub BTreeMap<TensorId, Vec<f32>>);

impl TensorSource for Tensors {
    fn tensor(&self, id: TensorId) -> Option<&[f32]> {
        self.0.get(&id).map(|v| v.as_slice())
    }
}

/// Blob bytes for a config and tensors; read back by the core before they are returned.
pub fn to_blob(cfg: &Config, tensors: &dyn TensorSource, precision: Precision) -> Result<Vec<u8>> {
    let mut buf = vec![0u8; blob::encoded_len(cfg, precision)];
    let n = blob::write(cfg, precision, tensors, &mut buf).map_err(|e| anyhow!("{e}"))?;
    buf.truncate(n);
    Model::from_bytes(&buf).map_err(|e| anyhow!("the written blob does not read back: {e}"))?;
    Ok(buf)
}
