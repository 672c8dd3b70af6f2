//! `deepga export`: an elite's weights as safetensors (PyTorch layout and names:
//! `conv1.weight` is `[out, in, kh, kw]`, `fc.weight` is `[out, in]`, the recurrent
//! kernel `recurrent.weight` is `[32, 1, 3, 3]` for `groups = 32` in the `thesis` layer
//! and `[32, 32, 3, 3]` in the author's variants), plus a JSON file describing the
//! architecture and the forward pass (`docs/networks.md`) so it can be rebuilt in Python.
use crate::genome::elite::EliteFile;
use crate::nn::{layout, recurrent_iters, Layout, Recurrent};
use crate::output::{write_new, FileError};
use serde::Serialize;
use std::path::{Path, PathBuf};
use tch::Tensor;

/// Errors of the export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("{0} already exists: nothing was overwritten (remove it or choose another --out)")]
    Exists(PathBuf),
    #[error("{path}: {msg}")]
    Mismatch { path: String, msg: String },
}

#[derive(Serialize)]
struct Described<'a> {
    format: &'static str,
    arch: String,
    /// The variant name (`none`, `thesis`, `released`, ...).
    recurrent: &'static str,
    recurrent_iters: Option<usize>,
    /// `evolvable`: the recurrent dropout probability.
    recurrent_dropout: Option<f32>,
    input: [usize; 3],
    actions: usize,
    padding: &'static str,
    forward: Vec<String>,
    tensors: Vec<(String, Vec<usize>)>,
    genome: &'a crate::genome::Genome,
    param_hash: &'a str,
}

fn tensors(l: &Layout, params: &[f32]) -> Vec<(String, Tensor)> {
    l.entries()
        .iter()
        .map(|e| {
            let dims: Vec<i64> = e.shape.iter().map(|&d| d as i64).collect();
            (
                e.name.clone(),
                Tensor::from_slice(&params[e.offset..e.offset + e.len]).reshape(&dims),
            )
        })
        .collect()
}

/// Writes `<stem>.safetensors` and `<stem>.json` (the suffixes appended to `stem`, so a
/// stem `elite.export` gives `elite.export.json`); refuses to overwrite either.
pub fn export(
    elite: &EliteFile,
    params: &[f32],
    stem: &Path,
) -> Result<(PathBuf, PathBuf), ExportError> {
    let with = |ext: &str| {
        let mut name = stem.as_os_str().to_owned();
        name.push(format!(".{ext}"));
        PathBuf::from(name)
    };
    let (st, js) = (with("safetensors"), with("json"));
    for p in [&st, &js] {
        if p.exists() {
            return Err(ExportError::Exists(p.to_path_buf()));
        }
    }
    let l = layout(&elite.net, elite.io);
    let ts = tensors(&l, params);
    let tmp = st.with_extension("safetensors.tmp");
    Tensor::write_safetensors(&ts, &tmp)?;
    std::fs::rename(&tmp, &st).map_err(|source| FileError::Write {
        path: st.clone(),
        source,
    })?;
    let k = recurrent_iters(&elite.net, elite.io);
    let mut forward = vec![
        "x: [batch, C, H, W] float in 0..1".to_string(),
        "TF SAME padding: pad (total // 2) before and the rest after, per spatial dim".into(),
        "h = relu(conv2d(pad(x), conv1, stride 4))".into(),
    ];
    forward.extend(recurrent_forward(
        elite.net.recurrent,
        k,
        elite.net.recurrent_dropout,
    ));
    forward.push("h = relu(conv2d(pad(h), conv2, stride 2))".into());
    if elite.net.arch == crate::nn::Arch::Large {
        forward.push("h = relu(conv2d(pad(h), conv3, stride 1))".into());
    }
    forward.push("h = relu(linear(flatten(h), fc)); y = linear(h, out); action = argmax(y) (lowest index on ties)".into());
    let desc = Described {
        format: "deepga-export-v2",
        arch: elite.net.tag(),
        recurrent: elite.net.recurrent.name(),
        recurrent_iters: elite.net.recurrent.is_some().then_some(k),
        recurrent_dropout: (elite.net.recurrent == Recurrent::Evolvable)
            .then_some(elite.net.recurrent_dropout),
        input: [elite.io.channels, elite.io.height, elite.io.width],
        actions: elite.io.actions,
        padding: "tf-same",
        forward,
        tensors: l
            .entries()
            .iter()
            .map(|e| (e.name.clone(), e.shape.clone()))
            .collect(),
        genome: &elite.genome,
        param_hash: &elite.param_hash,
    };
    write_new(
        &js,
        serde_json::to_string_pretty(&desc)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    Ok((st, js))
}

/// The recurrent layer's lines of the documented forward pass (`docs/networks.md`):
/// `o` is conv1's output after its ReLU, `conv(r)` is
/// `conv2d(r, recurrent.weight, stride 1, padding 1)` with no bias.
pub fn recurrent_forward(v: Recurrent, k: usize, dropout: f32) -> Vec<String> {
    let conv = "conv(r) = conv2d(r, recurrent.weight, stride 1, padding 1), no bias";
    match v {
        Recurrent::None => vec![],
        Recurrent::Thesis => vec![format!("o = h; p = o; repeat {k} times: p = relu(o + conv2d(p, recurrent.weight, padding 1, groups = channels)); h = p")],
        Recurrent::Released => vec![
            conv.into(),
            format!("o = h; r = o; repeat {k} times: r = r + conv(r); h = relu(r)"),
        ],
        Recurrent::Iotas => vec![
            conv.into(),
            format!("o = h; t = o * recurrent.multiplier.view(1, C, 1, 1); r = o; repeat {k} times: r = relu(conv(r) + t); h = relu(r)"),
        ],
        Recurrent::IotasLinear => vec![
            conv.into(),
            format!("o = h; t = o * recurrent.multiplier.view(1, C, 1, 1); r = o; repeat {k} times: r = conv(r) + t; h = relu(r)"),
        ],
        Recurrent::Evolvable => vec![
            conv.into(),
            format!("n[c] = min(round_half_even(abs(recurrent.gate[0, c] * {k})), {k}) per feature c; each forward pass, n[c] = 0 with probability {dropout} (recurrent dropout, drawn per episode lane)"),
            format!("o = h; r = o; for i in 0..{k}: if no n[c] > i: stop; a[c] = 1 if n[c] > i else 0; r = r + a.view(1, C, 1, 1) * conv(r); h = relu(r)"),
        ],
    }
}

/// Reads exported weights back into a flat parameter vector in layout order.
pub fn import(path: &Path, l: &Layout) -> Result<Vec<f32>, ExportError> {
    let ts = Tensor::read_safetensors(path)?;
    let mut out = vec![0f32; l.total()];
    for e in l.entries() {
        let t = ts
            .iter()
            .find(|(n, _)| n == &e.name)
            .ok_or_else(|| ExportError::Mismatch {
                path: path.display().to_string(),
                msg: format!("no tensor {}", e.name),
            })?;
        let shape: Vec<usize> = t.1.size().iter().map(|&d| d as usize).collect();
        if shape != e.shape {
            return Err(ExportError::Mismatch {
                path: path.display().to_string(),
                msg: format!("{} has shape {shape:?}, expected {:?}", e.name, e.shape),
            });
        }
        t.1.f_contiguous()?
            .f_copy_data(&mut out[e.offset..e.offset + e.len], e.len)?;
    }
    Ok(out)
}
