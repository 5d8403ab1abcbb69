#include "engine/distance/sequence_set.h"

#include <algorithm>
#include <cassert>
#include <string>
#include <utility>

namespace mocapdb::distance {

SequenceSet::SequenceSet(uint32_t dims) : dims_(dims) {}

SequenceSet::SequenceSet(const SequenceSet& other)
    : dims_(other.dims_),
      blocks_(other.blocks_),
      where_(other.where_),
      frames_(other.frames_),
      radii_(other.radii_),
      ids_(other.ids_),
      frame_sums_(other.frame_sums_),
      norm_sums_(other.norm_sums_) {}

SequenceSet& SequenceSet::operator=(const SequenceSet& other) {
  if (this != &other) *this = SequenceSet(other);
  return *this;
}

// A block another set references (through a copy or add_shared) is never
// written again: growing it could move the frames under that set's views.
// own_ and this set's blocks_ entry hold two references; more means shared.
void SequenceSet::start_own_block_if_shared() {
  if (own_ && own_.use_count() <= 2) return;
  own_ = std::make_shared<Block>();
  own_index_ = static_cast<uint32_t>(blocks_.size());
  blocks_.push_back(own_);
}

void SequenceSet::make_room(size_t floats) {
  if (own_->capacity() - own_->size() >= floats) return;
  if (own_->empty()) {
    own_->reserve(std::max(floats, kFirstBlockFloats));
    return;
  }
  const size_t next = std::max(floats, std::min(kMaxBlockFloats, 2 * own_->capacity()));
  own_ = std::make_shared<Block>();
  own_index_ = static_cast<uint32_t>(blocks_.size());
  blocks_.push_back(own_);
  own_->reserve(next);
}

void SequenceSet::reserve(size_t sequences, size_t total_frames) {
  if (total_frames > 0) {
    start_own_block_if_shared();
    make_room(3 * total_frames * dims_);  // frames + envelope
  }
  where_.reserve(sequences);
  frames_.reserve(sequences);
  radii_.reserve(sequences);
  ids_.reserve(sequences);
  frame_sums_.reserve(sequences * dims_);
  norm_sums_.reserve(sequences);
}

Status SequenceSet::check_shape(uint64_t id, SeqView seq) const {
  MOCAPDB_RETURN_IF_ERROR(check_sequence(seq).WithContext("sequence " + std::to_string(id)));
  if (seq.dims != dims_) {
    return Status::InvalidArgument("sequence " + std::to_string(id) + ": has " + std::to_string(seq.dims) +
                                   " dims, the set holds " + std::to_string(dims_));
  }
  return Status::OK();
}

size_t SequenceSet::append_frames(uint64_t id, SeqView seq, uint32_t envelope_radius) {
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  start_own_block_if_shared();
  make_room(3 * count);
  const size_t offset = own_->size();
  where_.push_back({own_index_, offset});
  own_->insert(own_->end(), seq.data, seq.data + count);
  own_->resize(offset + 3 * count);  // within capacity: never reallocates
  frames_.push_back(seq.frames);
  radii_.push_back(envelope_radius);
  ids_.push_back(id);
  return offset + count;
}

Status SequenceSet::checked_add(uint64_t id, SeqView seq, const SeqSummary& summary) {
  MOCAPDB_RETURN_IF_ERROR(check_shape(id, seq));
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  if (summary.upper.size() != count || summary.lower.size() != count ||
      summary.frame_sum.size() != dims_ || summary.envelope_radius == 0) {
    return Status::InvalidArgument("sequence " + std::to_string(id) +
                                   ": summary does not match the sequence (envelope " +
                                   std::to_string(summary.upper.size()) + "/" +
                                   std::to_string(summary.lower.size()) + " floats, expected " +
                                   std::to_string(count) + ")");
  }
  frame_sums_.insert(frame_sums_.end(), summary.frame_sum.begin(), summary.frame_sum.end());
  norm_sums_.push_back(summary.norm_sum);
  const size_t envelope_at = append_frames(id, seq, summary.envelope_radius);
  std::copy(summary.upper.begin(), summary.upper.end(), own_->begin() + static_cast<std::ptrdiff_t>(envelope_at));
  std::copy(summary.lower.begin(), summary.lower.end(),
            own_->begin() + static_cast<std::ptrdiff_t>(envelope_at + count));
  return Status::OK();
}

Status SequenceSet::checked_add_summarizing(uint64_t id, SeqView seq, const DistanceParams& params, Workspace& ws) {
  MOCAPDB_RETURN_IF_ERROR(check_shape(id, seq));
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  frame_sums_.resize(frame_sums_.size() + dims_);
  norm_sums_.push_back(0);
  const size_t envelope_at = append_frames(id, seq, 0);
  float* upper = own_->data() + envelope_at;
  // The copy in the block, not seq: the outputs must not overlap the input,
  // and the block's frames are what every later read sees.
  const SeqView stored{upper - count, seq.frames, seq.dims};
  radii_.back() = summarize_into(stored, params, upper, upper + count, frame_sums_.data() + frame_sums_.size() - dims_,
                                 &norm_sums_.back(), ws);
  return Status::OK();
}

SeqSummary SequenceSet::full_summary(size_t i) const {
  SeqSummary s;
  s.envelope_radius = radii_[i];
  s.frame_sum.assign(frame_sum(i), frame_sum(i) + dims_);
  s.norm_sum = norm_sums_[i];
  const size_t count = static_cast<size_t>(frames_[i]) * dims_;
  s.upper.assign(upper(i), upper(i) + count);
  s.lower.assign(lower(i), lower(i) + count);
  return s;
}

void SequenceSet::add_shared(const SequenceSet& from, size_t i) {
  assert(from.dims_ == dims_ && i < from.size());
  if (remap_from_ != &from || remap_.size() != from.blocks_.size()) {
    remap_from_ = &from;
    remap_.assign(from.blocks_.size(), UINT32_MAX);
  }
  const uint32_t b = from.where_[i].block;
  // The cache is keyed by the source's address, which a later set may reuse:
  // an entry counts only if it still names the source's block.
  if (remap_[b] >= blocks_.size() || blocks_[remap_[b]] != from.blocks_[b]) {
    uint32_t at = 0;
    while (at < blocks_.size() && blocks_[at] != from.blocks_[b]) ++at;
    if (at == blocks_.size()) blocks_.push_back(from.blocks_[b]);
    remap_[b] = at;
  }
  where_.push_back({remap_[b], from.where_[i].offset});
  frames_.push_back(from.frames_[i]);
  radii_.push_back(from.radii_[i]);
  ids_.push_back(from.ids_[i]);
  frame_sums_.insert(frame_sums_.end(), from.frame_sum(i), from.frame_sum(i) + dims_);
  norm_sums_.push_back(from.norm_sums_[i]);
}

void SequenceSet::add(uint64_t id, SeqView seq, const SeqSummary& summary) {
  [[maybe_unused]] const Status s = checked_add(id, seq, summary);
  assert(s.ok() && "SequenceSet::add: invalid sequence (use checked_add)");
}

}  // namespace mocapdb::distance
