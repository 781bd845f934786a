//! Timestamp queries around each stage of a recorded frame.

use super::{Context, Shared};
use crate::error::{Result, VkResultExt};
use ash::vk;
use std::sync::Arc;

/// Marks written between stages; `read` gives each stage's GPU time.
pub struct GpuTimer {
    pool: vk::QueryPool,
    capacity: u32,
    labels: Vec<String>,
    period_ns: f64,
    enabled: bool,
    shared: Arc<Shared>,
}

impl GpuTimer {
    /// A timer with room for `capacity` marks; it records nothing (and [`GpuTimer::read`]
    /// is empty) when the device's compute queue has no timestamps.
    pub fn new(ctx: &Context, capacity: u32) -> Result<Self> {
        let enabled = ctx.info().timestamps;
        let pool = unsafe {
            ctx.shared.device.create_query_pool(
                &vk::QueryPoolCreateInfo::default()
                    .query_type(vk::QueryType::TIMESTAMP)
                    .query_count(capacity),
                None,
            )
        }
        .vk("vkCreateQueryPool")?;
        ctx.name_object(pool, "topocast stage timestamps");
        Ok(GpuTimer {
            pool,
            capacity,
            labels: Vec::new(),
            period_ns: ctx.info().timestamp_period_ns as f64,
            enabled,
            shared: ctx.shared.clone(),
        })
    }

    /// Resets the pool; call once per recorded frame, before the first mark.
    pub fn begin(&mut self, cmd: vk::CommandBuffer) {
        self.labels.clear();
        unsafe {
            self.shared
                .device
                .cmd_reset_query_pool(cmd, self.pool, 0, self.capacity)
        };
    }

    /// Writes a timestamp after all earlier work; the time from the previous
    /// mark to this one is reported as stage `label`.
    pub fn mark(&mut self, cmd: vk::CommandBuffer, label: &str) {
        if !self.enabled || self.labels.len() as u32 >= self.capacity {
            return;
        }
        let index = self.labels.len() as u32;
        unsafe {
            self.shared.device.cmd_write_timestamp(
                cmd,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                self.pool,
                index,
            )
        };
        self.labels.push(label.to_string());
    }

    /// (stage, milliseconds) from the first mark to each later one, after the
    /// submission has completed. Empty when the queue has no timestamps.
    pub fn read(&self) -> Result<Vec<(String, f64)>> {
        let n = self.labels.len();
        if n < 2 {
            return Ok(Vec::new());
        }
        let mut data = vec![0u64; n];
        unsafe {
            self.shared.device.get_query_pool_results(
                self.pool,
                0,
                &mut data,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .vk("vkGetQueryPoolResults")?;
        Ok((1..n)
            .map(|i| {
                (
                    self.labels[i].clone(),
                    data[i].wrapping_sub(data[i - 1]) as f64 * self.period_ns / 1e6,
                )
            })
            .collect())
    }
}

impl Drop for GpuTimer {
    fn drop(&mut self) {
        unsafe { self.shared.device.destroy_query_pool(self.pool, None) };
    }
}
