// XLA FFI (CPU) kernel: exact event-driven granular gas, batched over
// realizations. Each realization runs the sequential algorithm of
// granular_core.h (binary heap) on its own; realizations are handed out to
// `threads` std::threads, so the results do not depend on the thread count.
//
// Inputs:  position (R, N) f64, velocity (R, N) f64, time (R,) f64,
//          t_end (R,) f64, law (GJ_LAW_FIELDS,) f64 (gj_law_field), guard
//          (GJ_GUARD_FIELDS,) f64 (gj_guard_field), last (R, N) f64 (the TC model:
//          last collision times relative to the start, -inf for none) or (1,) (no
//          collision memory).
// Outputs: position, velocity, time, last (as above), collisions (R,) s64,
//          contacts (R,) s64 (contact predictions), status (R,) s32 (GJ_*),
//          order correction (R,) f64 (largest move of the final order clamp),
//          islands from (R,) f64 (the time the island loop took over; inf where
//          the ordered loop ran throughout).
// Attributes: length f64, step s64 (sigma = inf), threads s64, mode s64
// (gj_mode; the island loops run laws without collision memory, exactly 1
// below a relative speed: island_core.h).
// A realization stopped by the guard comes back at the time of its last
// collision, with its status set; one whose work space cannot be allocated
// comes back unchanged with GJ_NO_MEMORY. When fewer threads can be started
// than asked for, the call runs on those (no exception crosses the FFI).

#include <algorithm>
#include <atomic>
#include <cstring>
#include <exception>
#include <thread>
#include <vector>

#include "granular_core.h"
#include "island_core.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

// The law and guard buffers: the order of LAW_FIELDS and GUARD_FIELDS in
// granjax/granular/native/__init__.py (a test checks that they agree).
enum gj_law_field {
  GJ_LAW_R0, GJ_LAW_DELTA, GJ_LAW_SIGMA, GJ_LAW_ELASTIC_TOLERANCE, GJ_LAW_ELASTIC_VELOCITY, GJ_LAW_TC_TIME,
  GJ_LAW_FIELDS
};
enum gj_guard_field {
  GJ_GUARD_WINDOW, GJ_GUARD_PATIENCE, GJ_GUARD_MAX_CONTACT_SHARE, GJ_GUARD_MAX_COLLISION_RATE,
  GJ_GUARD_CONTACT_RATE_FLOOR, GJ_GUARD_STALL_PATIENCE, GJ_GUARD_FIELDS
};

// The loop a call runs, as granjax.granular.native.KernelMode: the ordered loop
// (granular_core.h), the island loop (island_core.h) from the start, or the
// ordered loop until islands pay, then the island loop.
enum gj_mode { GJ_ORDERED = 0, GJ_ISLANDS = 1, GJ_ORDERED_THEN_ISLANDS = 2 };

static ffi::Error GranularEvolveImpl(
    ffi::Buffer<ffi::F64> position, ffi::Buffer<ffi::F64> velocity, ffi::Buffer<ffi::F64> time,
    ffi::Buffer<ffi::F64> t_end, ffi::Buffer<ffi::F64> law_values, ffi::Buffer<ffi::F64> guard_values,
    ffi::Buffer<ffi::F64> last, ffi::ResultBuffer<ffi::F64> position_out, ffi::ResultBuffer<ffi::F64> velocity_out,
    ffi::ResultBuffer<ffi::F64> time_out, ffi::ResultBuffer<ffi::F64> last_out, ffi::ResultBuffer<ffi::S64> collisions,
    ffi::ResultBuffer<ffi::S64> contacts, ffi::ResultBuffer<ffi::S32> status,
    ffi::ResultBuffer<ffi::F64> order_correction, ffi::ResultBuffer<ffi::F64> islands_from, double length,
    int64_t step, int64_t threads, int64_t mode) {
  auto dims = position.dimensions();
  if (dims.size() != 2 || dims[1] < 2 || velocity.element_count() != position.element_count() ||
      time.element_count() != static_cast<size_t>(dims[0]) ||
      t_end.element_count() != static_cast<size_t>(dims[0]) || law_values.element_count() != GJ_LAW_FIELDS ||
      guard_values.element_count() != GJ_GUARD_FIELDS ||
      (last.element_count() != 1 && last.element_count() != position.element_count()) || mode < GJ_ORDERED ||
      mode > GJ_ORDERED_THEN_ISLANDS || (mode != GJ_ORDERED && last.element_count() != 1)) {
    return ffi::Error::InvalidArgument("granjax_granular_evolve: inconsistent shapes");
  }
  const int64_t realizations = dims[0], n = dims[1];
  const double* m = law_values.typed_data();
  gj_law law;
  law.r0 = m[GJ_LAW_R0];
  law.delta = m[GJ_LAW_DELTA];
  law.sigma = m[GJ_LAW_SIGMA];
  law.step = step != 0;
  law.elastic_tolerance = m[GJ_LAW_ELASTIC_TOLERANCE];
  law.elastic_velocity = m[GJ_LAW_ELASTIC_VELOCITY];
  law.tc_time = m[GJ_LAW_TC_TIME];
  const bool memory = last.element_count() == position.element_count();
  const double* g = guard_values.typed_data();
  const double stall = g[GJ_GUARD_STALL_PATIENCE];
  gj_guard guard;
  guard.window = static_cast<int64_t>(g[GJ_GUARD_WINDOW]);
  guard.patience = static_cast<int64_t>(g[GJ_GUARD_PATIENCE]);
  guard.max_contact_share = g[GJ_GUARD_MAX_CONTACT_SHARE];
  guard.max_collision_rate = g[GJ_GUARD_MAX_COLLISION_RATE];
  guard.contact_rate_floor = g[GJ_GUARD_CONTACT_RATE_FLOOR];
  guard.stall_patience = stall < 0x1p62 ? static_cast<int64_t>(stall) : INT64_MAX;  // inf: stall rule off
  double* x = position_out->typed_data();
  double* v = velocity_out->typed_data();
  if (x != position.typed_data()) std::memcpy(x, position.typed_data(), position.size_bytes());
  if (v != velocity.typed_data()) std::memcpy(v, velocity.typed_data(), velocity.size_bytes());
  double* remembered = last_out->typed_data();
  if (remembered != last.typed_data()) std::memcpy(remembered, last.typed_data(), last.size_bytes());

  std::atomic<int64_t> next{0};
  auto work = [&]() {
    for (int64_t r; (r = next.fetch_add(1)) < realizations;) {
      const double start = time.typed_data()[r], end = t_end.typed_data()[r];
      double switched = mode == GJ_ISLANDS ? 0.0 : INFINITY;
      gj_result result =
          mode == GJ_ISLANDS ? ig_evolve(n, length, x + r * n, v + r * n, end - start, &law)
          : mode == GJ_ORDERED_THEN_ISLANDS
              ? ig_evolve_switching(n, length, x + r * n, v + r * n, end - start, &law, &guard, &switched)
              : gj_evolve(2, n, length, x + r * n, v + r * n, memory ? remembered + r * n : nullptr, end - start,
                          &law, &guard);
      islands_from->typed_data()[r] = start + switched;
      time_out->typed_data()[r] = result.status == GJ_OK ? end : start + result.reached;
      collisions->typed_data()[r] = result.collisions;
      contacts->typed_data()[r] = result.contacts;
      status->typed_data()[r] = result.status;
      order_correction->typed_data()[r] = result.order_correction;
    }
  };
  const int64_t helpers = std::max<int64_t>(0, std::min(threads, realizations) - 1);
  std::vector<std::thread> pool;
  try {
    pool.reserve(helpers);
    for (int64_t i = 0; i < helpers; ++i) pool.emplace_back(work);
  } catch (const std::exception&) {
    // fewer threads: those running share out every realization, and the bits
    // do not depend on how many there are
  }
  work();
  for (auto& thread : pool) thread.join();
  return ffi::Error::Success();
}

XLA_FFI_DEFINE_HANDLER_SYMBOL(GranjaxGranularEvolve, GranularEvolveImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::S64>>()
                                  .Ret<ffi::Buffer<ffi::S64>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Attr<double>("length")
                                  .Attr<int64_t>("step")
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("mode"));
