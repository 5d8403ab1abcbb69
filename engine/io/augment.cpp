#include "engine/io/augment.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "engine/core/portable_random.h"

namespace mocapdb::io {
namespace {

bool is_rotation(Channel c) { return c == Channel::kXrotation || c == Channel::kYrotation || c == Channel::kZrotation; }

Status check(const Motion& m, const AugmentOptions& o) {
  if (m.frame_count == 0 || m.channel_count == 0 || m.values.size() != m.frame_count * m.channel_count)
    return Status::InvalidArgument("augment: motion has no frames");
  if (!(m.frame_time > 0) || !std::isfinite(m.frame_time)) return Status::InvalidArgument("augment: frame_time must be > 0");
  for (const JointDef& j : m.joints)
    if (j.channel_begin + j.channels.size() > m.channel_count)
      return Status::InvalidArgument("augment: joint " + j.name + " has channels beyond the frame row");
  if (!(o.min_keep > 0 && o.min_keep <= 1)) return Status::InvalidArgument("augment: min_keep must be in (0, 1]");
  if (!(o.max_tempo >= 1 && o.max_tempo <= 10)) return Status::InvalidArgument("augment: max_tempo must be in [1, 10]");
  if (!(o.posture_deg >= 0 && o.posture_deg <= 90) || !(o.tremor_deg >= 0 && o.tremor_deg <= 90))
    return Status::InvalidArgument("augment: angles must be in [0, 90] degrees");
  if (o.tremor_period == 0) return Status::InvalidArgument("augment: tremor_period must be >= 1");
  return Status::OK();
}

// Smooth noise for one channel: knots every `period` frames, linear between.
void add_tremor(double* column, std::size_t stride, std::uint64_t frames, std::uint32_t period, double sigma,
                SeededRng& rng) {
  const auto noise = [&] { return sigma * standard_normal(rng); };
  double left = noise();
  double right = noise();
  for (std::uint64_t f = 0; f < frames; ++f) {
    const std::uint64_t phase = f % period;
    if (phase == 0 && f > 0) {
      left = right;
      right = noise();
    }
    const double t = static_cast<double>(phase) / period;
    column[f * stride] += left + (right - left) * t;
  }
}

}  // namespace

Result<Motion> augment_motion(const Motion& source, const AugmentOptions& options, std::uint64_t seed) {
  MOCAPDB_RETURN_IF_ERROR(check(source, options));
  SeededRng rng(seed);
  const auto unit = [&] { return uniform_unit(rng); };
  Motion out = source;
  out.values.clear();
  // Crop.
  const double keep = options.min_keep + (1 - options.min_keep) * unit();
  const std::uint64_t frames =
      std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::llround(keep * static_cast<double>(source.frame_count))));
  const std::uint64_t first = static_cast<std::uint64_t>(unit() * static_cast<double>(source.frame_count - frames));
  const std::size_t cc = source.channel_count;
  out.frame_count = frames;
  out.values.assign(source.values.begin() + static_cast<std::ptrdiff_t>(first * cc),
                    source.values.begin() + static_cast<std::ptrdiff_t>((first + frames) * cc));
  // Tempo: log-uniform so faster and slower are equally likely.
  const double log_tempo = std::log(options.max_tempo) * (2 * unit() - 1);
  out.frame_time = source.frame_time * std::exp(log_tempo);
  // Posture and tremor on every rotation channel.
  for (const JointDef& j : source.joints) {
    for (std::size_t c = 0; c < j.channels.size(); ++c) {
      if (!is_rotation(j.channels[c])) continue;
      double* column = out.values.data() + j.channel_begin + c;
      const double offset = options.posture_deg > 0 ? options.posture_deg * standard_normal(rng) : 0;
      for (std::uint64_t f = 0; f < frames; ++f) column[f * cc] += offset;
      if (options.tremor_deg > 0) add_tremor(column, cc, frames, options.tremor_period, options.tremor_deg, rng);
    }
  }
  return out;
}

}  // namespace mocapdb::io
