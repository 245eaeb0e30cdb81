// Allocation-free C ABI over ruckig::Ruckig<8> for parta-motion.
//
// The ruckig crate's cxx wrapper works on dynamic-DoF objects (std::vector storage) and copies
// every field across the FFI on each call. Here the DoF count is a compile-time constant, so the
// input, the calculator and the trajectory use std::array storage: after construction nothing in
// this file touches the heap. Every function is noexcept; errors are Ruckig's Result codes.

#include <cstddef>
#include <cstdint>
#include <new>

#include <ruckig/ruckig.hpp>

namespace {
constexpr std::size_t kDofs = 8;

// src/ffi.rs (`RuckigError::from_code`) mirrors these codes; fail the build if Ruckig moves them.
static_assert(ruckig::Result::Working == 0);
static_assert(ruckig::Result::Error == -1);
static_assert(ruckig::Result::ErrorInvalidInput == -100);
static_assert(ruckig::Result::ErrorTrajectoryDuration == -101);
static_assert(ruckig::Result::ErrorPositionalLimits == -102);
static_assert(ruckig::Result::ErrorZeroLimits == -104);
static_assert(ruckig::Result::ErrorExecutionTimeCalculation == -110);
static_assert(ruckig::Result::ErrorSynchronizationCalculation == -111);
}

extern "C" {

// Mirrors `RawInput` in src/ffi.rs (#[repr(C)]).
struct PartaRuckigInput {
    int32_t control_interface;  // 0 position, 1 velocity
    int32_t synchronization;    // 0 time, 1 time-if-necessary, 2 phase, 3 none
    double current_position[kDofs];
    double current_velocity[kDofs];
    double current_acceleration[kDofs];
    double target_position[kDofs];
    double target_velocity[kDofs];
    double target_acceleration[kDofs];
    double max_velocity[kDofs];
    double max_acceleration[kDofs];
    double max_jerk[kDofs];
};

struct PartaRuckig {
    ruckig::Ruckig<kDofs> otg;
    ruckig::InputParameter<kDofs> input;
    ruckig::Trajectory<kDofs> trajectory;

    explicit PartaRuckig(double delta_time): otg(delta_time) {}
};

PartaRuckig* parta_ruckig_new(double delta_time) noexcept {
    return new (std::nothrow) PartaRuckig(delta_time);
}

void parta_ruckig_free(PartaRuckig* self) noexcept {
    delete self;
}

std::size_t parta_ruckig_dofs() noexcept {
    return kDofs;
}

// Calculates a new trajectory from `in` into the instance's trajectory. Returns Ruckig's Result
// code (0 = working, i.e. success) and writes the duration [s] on success.
int32_t parta_ruckig_calculate(PartaRuckig* self, const PartaRuckigInput* in, double* duration) noexcept {
    auto& inp = self->input;
    inp.control_interface = static_cast<ruckig::ControlInterface>(in->control_interface);
    inp.synchronization = static_cast<ruckig::Synchronization>(in->synchronization);
    for (std::size_t i = 0; i < kDofs; ++i) {
        inp.current_position[i] = in->current_position[i];
        inp.current_velocity[i] = in->current_velocity[i];
        inp.current_acceleration[i] = in->current_acceleration[i];
        inp.target_position[i] = in->target_position[i];
        inp.target_velocity[i] = in->target_velocity[i];
        inp.target_acceleration[i] = in->target_acceleration[i];
        inp.max_velocity[i] = in->max_velocity[i];
        inp.max_acceleration[i] = in->max_acceleration[i];
        inp.max_jerk[i] = in->max_jerk[i];
    }
    const ruckig::Result result = self->otg.calculate(inp, self->trajectory);
    if (result == ruckig::Result::Working) {
        *duration = self->trajectory.get_duration();
    }
    return static_cast<int32_t>(result);
}

// Samples the last calculated trajectory at `time` [s] (clamped by Ruckig to [0, duration]
// semantics: past the end it continues from the final state).
void parta_ruckig_at_time(const PartaRuckig* self, double time, double* position, double* velocity, double* acceleration) noexcept {
    std::array<double, kDofs> p, v, a;
    self->trajectory.at_time(time, p, v, a);
    for (std::size_t i = 0; i < kDofs; ++i) {
        position[i] = p[i];
        velocity[i] = v[i];
        acceleration[i] = a[i];
    }
}

// Position extrema of the last calculated trajectory per DoF.
void parta_ruckig_position_extrema(const PartaRuckig* self, double* min, double* max) noexcept {
    std::array<ruckig::Bound, kDofs> extrema;
    self->trajectory.get_position_extrema(extrema);
    for (std::size_t i = 0; i < kDofs; ++i) {
        min[i] = extrema[i].min;
        max[i] = extrema[i].max;
    }
}

}  // extern "C"
