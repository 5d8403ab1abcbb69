// SequenceSet: the sequences an exact scan runs over, stored contiguously in
// blocks (one per set, plus the blocks it shares with the sets it was derived
// from through add_shared). Each sequence's LB_Keogh envelope is stored in
// the block right after its frames (frames, upper, lower: one contiguous run
// per sequence), so that a candidate's bound and its DTW read adjacent
// memory instead of three heap blocks and a summary object; the ERP sums
// (dims floats and a norm per sequence) are held in two arrays of the set.
//
// Thread-safety: const methods may be called from many threads; add(),
// checked_add(), checked_add_summarizing(), add_shared() and reserve() need
// exclusive access (and checked_add_summarizing's workspace is the caller's,
// one per thread). Views from view() and pointers from upper() / lower()
// stay valid as long as the set (blocks are never reallocated); pointers
// from frame_sum() until the next add or reserve(). If an add throws (bad_alloc), the
// set may hold a partial last entry and is to be discarded.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "engine/core/huge_page_allocator.h"
#include "engine/distance/distance.h"

namespace mocapdb::distance {

class SequenceSet {
 public:
  explicit SequenceSet(uint32_t dims);
  // A copy shares every block with the original (they are immutable once
  // written) and appends to a block of its own.
  SequenceSet(const SequenceSet& other);
  SequenceSet& operator=(const SequenceSet& other);
  SequenceSet(SequenceSet&&) noexcept = default;
  SequenceSet& operator=(SequenceSet&&) noexcept = default;

  // Appends a copy of seq with its summary (summarize(seq, params)).
  // REQUIRES: checked_add would succeed (asserted in debug builds). Ids
  // should be unique: scans break distance ties by id.
  void add(uint64_t id, SeqView seq, const SeqSummary& summary);
  // As add(), but returns InvalidArgument (naming the id) instead of adding
  // when seq fails check_sequence, has the wrong dims, or the summary's
  // array sizes do not match the sequence (e.g. decoded from damaged bytes).
  Status checked_add(uint64_t id, SeqView seq, const SeqSummary& summary);
  // As checked_add(id, seq, summarize(seq, params)), with the summary
  // computed straight into the set's block (summarize_into): no per-sequence
  // allocation once ws and the block have room — the load path's add.
  Status checked_add_summarizing(uint64_t id, SeqView seq, const DistanceParams& params, Workspace& ws);
  // Appends sequence i of `from` (same id, frames and summary) without
  // copying its frames or envelope: both sets then share the immutable
  // block, and `from` may be destroyed first; its ERP sums (dims floats)
  // are copied. Costs O(dims), which is what lets a newer snapshot's search
  // state be derived from the cached one cheaply.
  // REQUIRES: from.dims() == dims(), i < from.size().
  void add_shared(const SequenceSet& from, size_t i);
  void reserve(size_t sequences, size_t total_frames);

  uint32_t dims() const { return dims_; }
  size_t size() const { return ids_.size(); }
  size_t block_count() const { return blocks_.size(); }
  SeqView view(size_t i) const {
    return SeqView{blocks_[where_[i].block]->data() + where_[i].offset, frames_[i], dims_};
  }
  uint64_t id(size_t i) const { return ids_[i]; }
  // The summary given to add(), in place: its ERP sums (frame_sum(i): dims
  // floats, norm_sum(i)) held in one array for the set, its envelope
  // upper(i) / lower(i) (frames x dims floats each, in the sequence's block)
  // with radius envelope_radius(i).
  const float* frame_sum(size_t i) const { return frame_sums_.data() + i * dims_; }
  float norm_sum(size_t i) const { return norm_sums_[i]; }
  const float* upper(size_t i) const { return view(i).data + static_cast<size_t>(frames_[i]) * dims_; }
  const float* lower(size_t i) const { return upper(i) + static_cast<size_t>(frames_[i]) * dims_; }
  uint32_t envelope_radius(size_t i) const { return radii_[i]; }
  // The summary of sequence i as add() took it (to add it elsewhere).
  SeqSummary full_summary(size_t i) const;
  // Prefetch stages for a candidate visited out of order, each issued a few
  // candidates before the next, so that every load finds its address cached:
  // (1) the bookkeeping (block and offset, length, envelope radius);
  void prefetch_entry(size_t i) const {
    __builtin_prefetch(&where_[i]);
    __builtin_prefetch(&frames_[i]);
    __builtin_prefetch(&radii_[i]);
  }
  // (2) the first and last frames (what LB_Kim reads) and the start of the
  // envelope; then Cascade::prefetch for more of the envelope.
  void prefetch_frames(size_t i) const {
    const SeqView v = view(i);
    const size_t count = static_cast<size_t>(v.frames) * v.dims;
    __builtin_prefetch(v.data);
    __builtin_prefetch(v.data + count - 1);
    __builtin_prefetch(v.data + count);
    __builtin_prefetch(v.data + 2 * count);
  }

 private:
  struct Where {
    uint32_t block;  // index into blocks_
    size_t offset;   // first float of the sequence in that block
  };
  // Sequences back to back, each as frames, upper, lower (row-major,
  // frames x dims floats each). Only the block this
  // set appends to (own_) is ever written, and never once another set
  // references it (start_own_block_if_shared).
  using Block = HugePageVector<float>;
  uint32_t dims_;
  std::vector<std::shared_ptr<const Block>> blocks_;
  std::shared_ptr<Block> own_;  // == blocks_[own_index_] once created
  uint32_t own_index_ = 0;
  std::vector<Where> where_;
  std::vector<uint32_t> frames_;
  std::vector<uint32_t> radii_;  // envelope radius per sequence
  std::vector<uint64_t> ids_;
  std::vector<float> frame_sums_;  // dims per sequence
  std::vector<float> norm_sums_;
  void start_own_block_if_shared();
  // Room for `floats` more in own_ without reallocating it (which would copy
  // every sequence it holds and touch twice the memory): a block never
  // grows past its capacity; when it is full a new one, twice as large up to
  // kMaxBlockFloats, takes the appends.
  static constexpr size_t kFirstBlockFloats = size_t{1} << 16;  // 256 KiB
  static constexpr size_t kMaxBlockFloats = size_t{1} << 22;    // 16 MiB
  void make_room(size_t floats);
  // The shape checks of checked_add (InvalidArgument naming the id).
  Status check_shape(uint64_t id, SeqView seq) const;
  // Room for seq, its frames copied in, its bookkeeping appended; the
  // envelope's 2 x frames x dims floats are reserved (not initialised: the
  // caller writes them) at the returned offset in own_ and the sums left for
  // the caller.
  size_t append_frames(uint64_t id, SeqView seq, uint32_t envelope_radius);
  // add_shared's map from the source set's block indices to ours (a hint:
  // each entry is checked against the block it names).
  const SequenceSet* remap_from_ = nullptr;
  std::vector<uint32_t> remap_;
};

}  // namespace mocapdb::distance
