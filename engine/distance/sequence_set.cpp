#include "engine/distance/sequence_set.h"

#include <cassert>
#include <string>
#include <utility>

namespace mocapdb::distance {

SequenceSet::SequenceSet(uint32_t dims) : dims_(dims) {}

void SequenceSet::reserve(size_t sequences, size_t total_frames) {
  data_.reserve(total_frames * dims_);
  offsets_.reserve(sequences);
  frames_.reserve(sequences);
  ids_.reserve(sequences);
  summaries_.reserve(sequences);
}

Status SequenceSet::checked_add(uint64_t id, SeqView seq, SeqSummary summary) {
  const std::string where = "sequence " + std::to_string(id);
  MOCAPDB_RETURN_IF_ERROR(check_sequence(seq).WithContext(where));
  if (seq.dims != dims_) {
    return Status::InvalidArgument(where + ": has " + std::to_string(seq.dims) +
                                   " dims, the set holds " + std::to_string(dims_));
  }
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  if (summary.upper.size() != count || summary.lower.size() != count ||
      summary.frame_sum.size() != dims_ || summary.envelope_radius == 0) {
    return Status::InvalidArgument(where + ": summary does not match the sequence (envelope " +
                                   std::to_string(summary.upper.size()) + "/" +
                                   std::to_string(summary.lower.size()) + " floats, expected " +
                                   std::to_string(count) + ")");
  }
  offsets_.push_back(data_.size() / dims_);
  data_.insert(data_.end(), seq.data, seq.data + count);
  frames_.push_back(seq.frames);
  ids_.push_back(id);
  summaries_.push_back(std::move(summary));
  return Status::OK();
}

void SequenceSet::add(uint64_t id, SeqView seq, SeqSummary summary) {
  [[maybe_unused]] const Status s = checked_add(id, seq, std::move(summary));
  assert(s.ok() && "SequenceSet::add: invalid sequence (use checked_add)");
}

}  // namespace mocapdb::distance
