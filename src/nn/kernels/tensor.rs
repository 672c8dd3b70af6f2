//! The FFI of `nn`: views of the network's own buffers as libtorch tensors
//! (`from_blob`), and libtorch's feature maps as slices for the Rust recurrent layers.
use crate::nn::NetError;
use tch::{Device, Kind, Tensor};

/// A tensor of `shape` viewing `buf[offset..]`, without a copy.
///
/// The tensor does not borrow `buf` (libtorch holds a raw pointer): the caller keeps
/// the buffer alive, at the same address and at its size for as long as the tensor
/// lives. `Network` does: every view is stored in the `Network` that owns the buffer,
/// whose heap memory never moves or reallocates (buffers are created at full size and
/// never resized), and the tensors are dropped before the buffers (field order).
pub fn view(buf: &[f32], offset: usize, shape: &[usize]) -> Result<Tensor, NetError> {
    let end = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .and_then(|len| offset.checked_add(len));
    if end.is_none_or(|end| end > buf.len()) {
        return Err(NetError::Invalid("tensor view out of bounds".into()));
    }
    let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    // SAFETY: the range [offset, offset + len) lies inside `buf` (checked above), and
    // the caller keeps `buf` in place while the tensor lives (this function's contract,
    // kept by `Network`: see above).
    let t = unsafe {
        Tensor::f_from_blob(
            buf.as_ptr().add(offset) as *const u8,
            &dims,
            &[],
            Kind::Float,
            Device::Cpu,
        )?
    };
    Ok(t)
}

/// Runs `f` from the maps of `o` into a new tensor of `shape` (both contiguous f32 of
/// the same size, checked): how the Rust recurrent kernels read and write libtorch's
/// feature maps without copies.
pub fn on_maps(
    o: &Tensor,
    shape: [usize; 4],
    f: impl FnOnce(&[f32], &mut [f32]),
) -> Result<Tensor, NetError> {
    let len: usize = shape.iter().product();
    let o = o.f_contiguous()?;
    let dims = shape.map(|d| d as i64);
    let out = Tensor::f_empty(dims, (Kind::Float, Device::Cpu))?;
    if o.numel() != len || out.numel() != len || o.kind() != Kind::Float {
        return Err(NetError::Invalid(
            "recurrent layer: unexpected feature-map shape".into(),
        ));
    }
    // SAFETY: `o` and `out` are contiguous f32 CPU tensors of exactly `len` elements
    // (checked above), alive until the end of this function; `out` was just allocated,
    // so nothing else reads or writes it while the slices live.
    let (o_s, out_s) = unsafe {
        (
            std::slice::from_raw_parts(o.data_ptr() as *const f32, len),
            std::slice::from_raw_parts_mut(out.data_ptr() as *mut f32, len),
        )
    };
    f(o_s, out_s);
    Ok(out)
}
