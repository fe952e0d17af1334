//! The wgpu backend: the blend loops (forward and backward) as WGSL compute shaders
//! (`shaders/`), one workgroup per 16x16 tile. Projection, depth sort and tile binning
//! use the CPU code (so both backends blend the same lists), and so does the chain
//! from per-splat 2D gradients back to the parameters.

use super::project::{self, Grad2D, Splat, View};
use super::raster::{self, State};
use super::{check_backward, Grads, Params, RenderError, RenderOutput};
use crate::scene::Camera;
use wgpu::util::DeviceExt;

/// A splat as the shaders read it (64 bytes).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuSplat {
    /// x, y, conic a, conic b, conic c, opacity, r, g, b, depth, 0, 0.
    f: [f32; 12],
    /// Pixel box `[x0, y0, x1, y1)`.
    rect: [u32; 4],
}

/// Per-frame constants.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Frame {
    width: u32,
    height: u32,
    tiles_x: u32,
    pad: u32,
    bg: [f32; 4],
}

/// A wgpu device with the renderer's pipelines.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    forward: wgpu::ComputePipeline,
    backward: wgpu::ComputePipeline,
    max_binding: u64,
    /// Adapter name and backend, for reports.
    pub adapter: String,
}

fn gpu_err(what: &str, e: impl std::fmt::Display) -> RenderError {
    RenderError::Invalid(format!("wgpu: {what}: {e}"))
}

fn pack(splats: &[Splat<f32>]) -> Vec<GpuSplat> {
    splats
        .iter()
        .map(|s| GpuSplat {
            f: [
                s.xy[0], s.xy[1], s.conic[0], s.conic[1], s.conic[2], s.opacity, s.color[0],
                s.color[1], s.color[2], s.depth, 0.0, 0.0,
            ],
            rect: s.rect,
        })
        .collect()
}

impl Gpu {
    /// Opens the first adapter wgpu finds (Vulkan, e.g. Mesa lavapipe on a CPU-only
    /// machine); `Ok(None)` when there is none.
    pub fn new() -> Result<Option<Gpu>, RenderError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let Ok(adapter) =
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            }))
        else {
            return Ok(None);
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("riggs render"),
            required_limits: wgpu::Limits {
                max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
                max_buffer_size: limits.max_buffer_size,
                ..wgpu::Limits::default()
            },
            ..Default::default()
        }))
        .map_err(|e| gpu_err("request_device", e))?;
        let pipeline = |name: &str, src: &str| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let forward = pipeline(
            "blend_forward",
            concat!(
                include_str!("../../shaders/blend_common.wgsl"),
                include_str!("../../shaders/blend_forward.wgsl")
            ),
        );
        let backward = pipeline(
            "blend_backward",
            concat!(
                include_str!("../../shaders/blend_common.wgsl"),
                include_str!("../../shaders/blend_backward.wgsl")
            ),
        );
        Ok(Some(Gpu {
            device,
            queue,
            forward,
            backward,
            max_binding: limits
                .max_storage_buffer_binding_size
                .min(limits.max_buffer_size),
            adapter: format!("{} ({:?})", info.name, info.backend),
        }))
    }

    /// A storage buffer holding `data` (at least one 64-byte splat: bindings may not be
    /// smaller than one element).
    fn storage(
        &self,
        name: &str,
        data: &[u8],
        extra: wgpu::BufferUsages,
    ) -> Result<wgpu::Buffer, RenderError> {
        if data.len() as u64 > self.max_binding {
            return Err(RenderError::Invalid(format!(
                "wgpu: {name} needs {} MiB, the adapter binds at most {} MiB",
                data.len() >> 20,
                self.max_binding >> 20
            )));
        }
        let mut small = [0u8; 64];
        let contents = if data.len() < 64 {
            small[..data.len()].copy_from_slice(data);
            &small[..]
        } else {
            data
        };
        Ok(self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(name),
                contents,
                usage: wgpu::BufferUsages::STORAGE | extra,
            }))
    }

    fn uniform(&self, f: &Frame) -> wgpu::Buffer {
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("frame"),
                contents: bytemuck::bytes_of(f),
                usage: wgpu::BufferUsages::UNIFORM,
            })
    }

    /// Runs `pipeline` over the tiles with `buffers` bound in order, then copies
    /// `read` back (one vector of bytes per buffer).
    fn dispatch(
        &self,
        pipeline: &wgpu::ComputePipeline,
        buffers: &[&wgpu::Buffer],
        groups: (u32, u32),
        read: &[&wgpu::Buffer],
    ) -> Result<Vec<Vec<u8>>, RenderError> {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let bind = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        if groups.0 > 0 && groups.1 > 0 {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, &bind, &[]);
            pass.dispatch_workgroups(groups.0, groups.1, 1);
        }
        let staging: Vec<wgpu::Buffer> = read
            .iter()
            .map(|b| {
                let s = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("readback"),
                    size: b.size(),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(b, 0, &s, 0, b.size());
                s
            })
            .collect();
        self.queue.submit([enc.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        for (i, s) in staging.iter().enumerate() {
            let tx = tx.clone();
            s.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = tx.send((i, r));
            });
        }
        drop(tx);
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| gpu_err("poll", e))?;
        for (_, r) in rx.iter() {
            r.map_err(|e| gpu_err("map", e))?;
        }
        staging
            .iter()
            .map(|s| {
                let v = s
                    .get_mapped_range(..)
                    .map_err(|e| gpu_err("mapped range", e))?
                    .to_vec();
                s.unmap();
                Ok(v)
            })
            .collect()
    }

    /// [`super::forward`] with the blend on the GPU (f32).
    pub fn forward(
        &self,
        params: &Params<f32>,
        camera: &Camera,
        background: [f32; 3],
    ) -> Result<RenderOutput<f32>, RenderError> {
        params.validate()?;
        let view = View::<f32>::new(camera);
        let splats = project::project_all(params, &view);
        let (w, h) = (view.width, view.height);
        let (tiles_x, tiles_y, tile_start, entries) = raster::bin(&splats, w, h);
        let npix = w as usize * h as usize;
        let frame = self.uniform(&Frame {
            width: w,
            height: h,
            tiles_x,
            pad: 0,
            bg: [background[0], background[1], background[2], 0.0],
        });
        let none = wgpu::BufferUsages::empty();
        let b_splats = self.storage("splats", bytemuck::cast_slice(&pack(&splats)), none)?;
        let b_start = self.storage("tile_start", bytemuck::cast_slice(&tile_start), none)?;
        let b_entries = self.storage("entries", bytemuck::cast_slice(&entries), none)?;
        let zeros = vec![0u8; npix * 16];
        let src = wgpu::BufferUsages::COPY_SRC;
        let b_rgba = self.storage("rgba", &zeros, src)?;
        let b_state = self.storage("state", &zeros, src)?;
        let got = self.dispatch(
            &self.forward,
            &[&frame, &b_splats, &b_start, &b_entries, &b_rgba, &b_state],
            (tiles_x, tiles_y),
            &[&b_rgba, &b_state],
        )?;
        let rgba: &[[f32; 4]] = bytemuck::cast_slice(&got[0]);
        let state: &[[f32; 4]] = bytemuck::cast_slice(&got[1]);
        let (rgba, state) = (&rgba[..npix], &state[..npix]);
        Ok(RenderOutput {
            width: w,
            height: h,
            rgb: rgba.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            alpha: rgba.iter().map(|p| p[3]).collect(),
            depth: state.iter().map(|p| p[0]).collect(),
            background,
            state: State {
                splats,
                tiles_x,
                tiles_y,
                tile_start,
                entries,
                final_t: state.iter().map(|p| p[1]).collect(),
                n_contrib: state.iter().map(|p| p[2].to_bits()).collect(),
                blend_evals: 0,
            },
        })
    }

    /// [`super::backward`] with the reverse blend on the GPU (f32); `out` may come from
    /// either backend.
    pub fn backward(
        &self,
        params: &Params<f32>,
        camera: &Camera,
        out: &RenderOutput<f32>,
        d_rgb: &[[f32; 3]],
        d_alpha: &[f32],
    ) -> Result<Grads<f32>, RenderError> {
        check_backward(params, camera, out, d_rgb, d_alpha)?;
        let view = View::<f32>::new(camera);
        let st = &out.state;
        let n = st.splats.len();
        let frame = self.uniform(&Frame {
            width: out.width,
            height: out.height,
            tiles_x: st.tiles_x,
            pad: 0,
            bg: [out.background[0], out.background[1], out.background[2], 0.0],
        });
        let none = wgpu::BufferUsages::empty();
        let pix: Vec<[f32; 2]> = st
            .final_t
            .iter()
            .zip(&st.n_contrib)
            .map(|(&t, &c)| [t, f32::from_bits(c)])
            .collect();
        let dpix: Vec<[f32; 4]> = d_rgb
            .iter()
            .zip(d_alpha)
            .map(|(c, &a)| [c[0], c[1], c[2], a])
            .collect();
        let b_splats = self.storage("splats", bytemuck::cast_slice(&pack(&st.splats)), none)?;
        let b_start = self.storage("tile_start", bytemuck::cast_slice(&st.tile_start), none)?;
        let b_entries = self.storage("entries", bytemuck::cast_slice(&st.entries), none)?;
        let b_pix = self.storage("pixel state", bytemuck::cast_slice(&pix), none)?;
        let b_dpix = self.storage("pixel gradients", bytemuck::cast_slice(&dpix), none)?;
        let b_grads = self.storage(
            "splat gradients",
            &vec![0u8; n * 9 * 4],
            wgpu::BufferUsages::COPY_SRC,
        )?;
        let got = self.dispatch(
            &self.backward,
            &[
                &frame, &b_splats, &b_start, &b_entries, &b_pix, &b_dpix, &b_grads,
            ],
            (st.tiles_x, st.tiles_y),
            &[&b_grads],
        )?;
        let flat: &[f32] = bytemuck::cast_slice(&got[0]);
        let d2: Vec<Grad2D<f32>> = (0..n)
            .map(|i| std::array::from_fn(|k| flat[i * 9 + k]))
            .collect();
        Ok(project::backward_all(params, &view, &d2))
    }
}
