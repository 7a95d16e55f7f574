// hybridmap.v1 messages → client value types, shared by Client and ScanUploader. Internal to the
// client library (client.h itself exposes no generated types).
#ifndef HYBRIDMAP_CLIENT_PROTO_CONVERSION_H_
#define HYBRIDMAP_CLIENT_PROTO_CONVERSION_H_

#include "client/client.h"
#include "core/pose.h"
#include "hybridmap/v1/ingest.pb.h"
#include "hybridmap/v1/types.pb.h"
#include "proto/wire.h"

namespace hybridmap::client {

// Poses, vectors and tile keys: the shared wire conversions (the server validated them).
using wire::FromProto;
ScanState FromProto(v1::ScanState state);
SensorKind FromProto(v1::SensorKind kind);  // kUnspecified for a value this client does not know
v1::SensorKind ToProto(SensorKind kind);
RegistrationQuality FromProto(const v1::RegistrationQuality& proto);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_PROTO_CONVERSION_H_
