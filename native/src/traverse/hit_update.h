// Merging a packet's triangle hits into its closest-hit record with the same rule as the
// single-ray kernel: smaller t wins, and on equal t the lower primitive id.
#pragma once

#include "../simd/isa.h"

#include <cstdint>

#include "../simd/vfloat4.h"
#include "packet.h"
#include "query.h"
#include "triangle_packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

// Starts a packet's search: nothing found, culling at each ray's own tmax.
template <class VF>
inline void begin_packet_search(const RayPacket<VF>& packet, PacketHitsOf<VF>& best) {
    best.t = select(packet.valid, packet.tmax, best.t);
    best.cull = best.t;
}

template <class VF>
inline void merge_packet_hits(const RayPacket<VF>& packet, typename VF::Mask hit, const PacketTriangleHitOf<VF>& th,
                              std::uint32_t prim, PacketHitsOf<VF>& best) {
    const auto closer = hit & (th.t < best.t);
    int take = closer.bits();
    // Hits up to the culling distance are candidates; only equal distances are ties.
    const int ties = (hit & (th.t == best.t)).bits();
    for (int bits = ties; bits; bits &= bits - 1) {
        const int i = first_lane(bits);
        if (prim < static_cast<std::uint32_t>(best.prim[i])) take |= 1 << i;
    }
    if (!take) return;
    const auto mask = VF::Mask::from_bits(take);
    best.t = select(mask, th.t, best.t);
    const VF slack_end = th.t + VF(kTieSlack) * (th.t + packet.reach);
    best.cull = select(mask, select(slack_end < packet.tmax, slack_end, packet.tmax), best.cull);
    best.u = select(mask, th.u, best.u);
    best.v = select(mask, th.v, best.v);
    for (int bits = take; bits; bits &= bits - 1) best.prim[first_lane(bits)] = static_cast<std::int32_t>(prim);
}

TANDEM_ISA_END
}  // namespace tandem
