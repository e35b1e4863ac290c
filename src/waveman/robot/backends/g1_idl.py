"""The Unitree RPC types (IDL module ``unitree_api::msg::dds_``) as cyclonedds structs, field for
field as the public SDK defines them. All final: plain CDR (XCDR1), as the SDK's idlc 0.10.2
generates them. Imports cyclonedds (``g1_dds`` imports this module lazily). No ``from
__future__ import annotations``: cyclonedds reads the field annotations as types.
"""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import int32, int64, sequence, uint8


@dataclass
class RequestIdentity_(IdlStruct, typename="unitree_api::msg::dds_::RequestIdentity_"):
    id: int64
    api_id: int64


@dataclass
class RequestLease_(IdlStruct, typename="unitree_api::msg::dds_::RequestLease_"):
    id: int64


@dataclass
class RequestPolicy_(IdlStruct, typename="unitree_api::msg::dds_::RequestPolicy_"):
    priority: int32
    noreply: bool


@dataclass
class RequestHeader_(IdlStruct, typename="unitree_api::msg::dds_::RequestHeader_"):
    identity: RequestIdentity_
    lease: RequestLease_
    policy: RequestPolicy_


@dataclass
class Request_(IdlStruct, typename="unitree_api::msg::dds_::Request_"):
    header: RequestHeader_
    parameter: str
    binary: sequence[uint8]


@dataclass
class ResponseStatus_(IdlStruct, typename="unitree_api::msg::dds_::ResponseStatus_"):
    code: int32


@dataclass
class ResponseHeader_(IdlStruct, typename="unitree_api::msg::dds_::ResponseHeader_"):
    identity: RequestIdentity_
    status: ResponseStatus_


@dataclass
class Response_(IdlStruct, typename="unitree_api::msg::dds_::Response_"):
    header: ResponseHeader_
    data: str
    binary: sequence[uint8]


def request_topic(service: str) -> str:
    return f"rt/api/{service}/request"


def response_topic(service: str) -> str:
    return f"rt/api/{service}/response"
