"""Vulkan instance, optional validation layer, and physical-device choice."""
from __future__ import annotations

import contextlib
import glob
import os
import threading
from dataclasses import dataclass

import vulkan as vk

from ..errors import DeviceError

VALIDATION_LAYER = "VK_LAYER_KHRONOS_validation"
API_VERSION = vk.VK_MAKE_VERSION(1, 3, 0)


def validation_requested() -> bool:
    return os.environ.get("VKPIPE_VALIDATION", "") not in ("", "0")


def lavapipe_driver_file() -> str | None:
    """lavapipe's ICD manifests in the directories the Vulkan loader searches
    (joined with os.pathsep: on a multiarch system the loader skips the ones
    of the other architecture), or None."""
    home = os.path.expanduser("~")
    config = [os.environ.get("XDG_CONFIG_HOME") or os.path.join(home, ".config")]
    config += (os.environ.get("XDG_CONFIG_DIRS") or "/etc/xdg").split(":") + ["/etc"]
    data = [os.environ.get("XDG_DATA_HOME") or os.path.join(home, ".local", "share")]
    data += (os.environ.get("XDG_DATA_DIRS") or "/usr/local/share:/usr/share").split(":")
    # An empty or relative entry would make the loader (and this search) look in the current directory.
    found = [path for base in config + data if os.path.isabs(base)
             for path in sorted(glob.glob(os.path.join(base, "vulkan", "icd.d", "lvp_icd*.json")))]
    return os.pathsep.join(dict.fromkeys(found)) or None


# The loader reads VK_DRIVER_FILES from the process environment when an instance
# is created, so vkpipe sets it for that call only, under this lock (two vkpipe
# instances made at once in two threads do not see each other's setting). Code
# outside vkpipe that creates an instance or starts a process in that window
# would see it too: a few milliseconds, once per Renderer.
_ENVIRONMENT_LOCK = threading.Lock()


@contextlib.contextmanager
def _only_driver(manifest: str | None):
    """Point the loader at these ICD manifests while an instance is created,
    unless the user chose drivers themselves."""
    names = ("VK_DRIVER_FILES", "VK_ICD_FILENAMES")
    with _ENVIRONMENT_LOCK:
        if manifest is None or any(name in os.environ for name in names):
            yield
            return
        os.environ["VK_DRIVER_FILES"] = manifest
        try:
            yield
        finally:
            os.environ.pop("VK_DRIVER_FILES", None)


@dataclass(frozen=True)
class PhysicalDeviceInfo:
    """A Vulkan physical device as vkpipe reports and chooses it."""
    handle: object
    name: str
    api_version: str
    driver: str
    device_type: str
    index: int


_DEVICE_TYPES = {
    vk.VK_PHYSICAL_DEVICE_TYPE_OTHER: "other",
    vk.VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: "integrated GPU",
    vk.VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: "discrete GPU",
    vk.VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: "virtual GPU",
    vk.VK_PHYSICAL_DEVICE_TYPE_CPU: "CPU",
}


def _version_string(version: int) -> str:
    return f"{version >> 22}.{(version >> 12) & 0x3FF}.{version & 0xFFF}"


class Instance:
    """A VkInstance; with validation on, it collects every validation message.

    ``messages`` holds (severity, text) tuples. The debug callback is a cffi
    callback owned by this object (not the vulkan package's module-global
    one), so two instances never overwrite each other's collector.
    """

    def __init__(self, *, validation: bool | None = None, lavapipe_only: bool = False) -> None:
        """``lavapipe_only`` loads only lavapipe's driver where it is installed
        (the default device choice takes it anyway): the loader otherwise loads
        and initializes every installed driver (radv, anv, …), ~15 ms of a cold
        start and ~6 MiB. Without a lavapipe device it falls back to all drivers."""
        self.validation = validation_requested() if validation is None else validation
        self.messages: list[tuple[str, str]] = []
        self.handle = None
        self._messenger = None
        self._callback = None
        layers: list[str] = []
        extensions: list[str] = []
        if self.validation:
            available = {p.layerName for p in vk.vkEnumerateInstanceLayerProperties()}
            if VALIDATION_LAYER not in available:
                raise DeviceError(
                    f"VKPIPE_VALIDATION=1 but the layer {VALIDATION_LAYER} is not installed "
                    "(hint: apt-get install vulkan-validationlayers)")
            layers.append(VALIDATION_LAYER)
            extensions.append(vk.VK_EXT_DEBUG_UTILS_EXTENSION_NAME)
        app_info = vk.VkApplicationInfo(
            sType=vk.VK_STRUCTURE_TYPE_APPLICATION_INFO, pApplicationName="vkpipe",
            applicationVersion=1, pEngineName="vkpipe", engineVersion=1, apiVersion=API_VERSION)
        create_info = vk.VkInstanceCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO, pApplicationInfo=app_info,
            enabledLayerCount=len(layers), ppEnabledLayerNames=layers or None,
            enabledExtensionCount=len(extensions), ppEnabledExtensionNames=extensions or None)
        manifest = lavapipe_driver_file() if lavapipe_only else None
        if manifest is not None:
            try:
                self.handle = self._create(create_info, manifest)
            except DeviceError:
                self.handle = None
            if self.handle is not None and not self._has_devices():
                vk.vkDestroyInstance(self.handle, None)
                self.handle = None
        if self.handle is None:
            self.handle = self._create(create_info, None)
        if self.validation:
            self._create_messenger()

    def _has_devices(self) -> bool:
        try:
            return bool(vk.vkEnumeratePhysicalDevices(self.handle))
        except vk.VkError:
            return False

    @staticmethod
    def _create(create_info, manifest: str | None):
        try:
            with _only_driver(manifest):
                return vk.vkCreateInstance(create_info, None)
        except (vk.VkError, OSError) as error:
            raise DeviceError(f"cannot create a Vulkan instance: {type(error).__name__} "
                              "(hint: apt-get install mesa-vulkan-drivers libvulkan1)") from None

    def _create_messenger(self) -> None:
        ffi = vk.ffi

        def on_message(severity, types, data, user_data):  # noqa: ARG001
            text = ffi.string(data.pMessage).decode("utf-8", "replace")
            level = ("error" if severity & vk.VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT
                     else "warning")
            self.messages.append((level, text))
            return vk.VK_FALSE

        self._callback = ffi.callback("PFN_vkDebugUtilsMessengerCallbackEXT", on_message)
        info = ffi.new("VkDebugUtilsMessengerCreateInfoEXT*", {
            "sType": vk.VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CREATE_INFO_EXT,
            "messageSeverity": (vk.VK_DEBUG_UTILS_MESSAGE_SEVERITY_WARNING_BIT_EXT
                                | vk.VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT),
            "messageType": (vk.VK_DEBUG_UTILS_MESSAGE_TYPE_GENERAL_BIT_EXT
                            | vk.VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT
                            | vk.VK_DEBUG_UTILS_MESSAGE_TYPE_PERFORMANCE_BIT_EXT),
            "pfnUserCallback": self._callback,
        })
        create = vk.vkGetInstanceProcAddr(self.handle, "vkCreateDebugUtilsMessengerEXT")
        self._messenger = create(self.handle, info[0], None)

    def physical_devices(self) -> list[PhysicalDeviceInfo]:
        devices = []
        for index, handle in enumerate(vk.vkEnumeratePhysicalDevices(self.handle)):
            props = vk.vkGetPhysicalDeviceProperties(handle)
            driver = ""
            try:
                driver_props = vk.VkPhysicalDeviceDriverProperties(
                    sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES)
                props2 = vk.VkPhysicalDeviceProperties2(
                    sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2, pNext=driver_props)
                vk.vkGetPhysicalDeviceProperties2(handle, props2)
                driver = (vk.ffi.string(driver_props.driverName).decode()
                          + " " + vk.ffi.string(driver_props.driverInfo).decode())
            except (vk.VkError, AttributeError, TypeError):
                pass
            devices.append(PhysicalDeviceInfo(
                handle=handle, name=props.deviceName, index=index,
                api_version=_version_string(props.apiVersion), driver=driver.strip(),
                device_type=_DEVICE_TYPES.get(props.deviceType, "unknown")))
        return devices

    def choose_device(self, name: str | None = None) -> PhysicalDeviceInfo:
        """The contract's rule: a substring of the device name, else lavapipe, else the first."""
        devices = self.physical_devices()
        if not devices:
            raise DeviceError("no Vulkan device found "
                              "(hint: apt-get install mesa-vulkan-drivers for lavapipe)")
        if name:
            matches = [d for d in devices if name.lower() in d.name.lower()]
            if not matches:
                known = ", ".join(repr(d.name) for d in devices)
                raise DeviceError(f"--device {name!r} matches no Vulkan device (have: {known})")
            return matches[0]
        for device in devices:
            if "llvmpipe" in device.name.lower():
                return device
        return devices[0]

    def validation_errors(self) -> list[str]:
        return [text for _, text in self.messages]

    def close(self) -> None:
        if self._messenger is not None:
            destroy = vk.vkGetInstanceProcAddr(self.handle, "vkDestroyDebugUtilsMessengerEXT")
            destroy(self.handle, self._messenger, None)
            self._messenger = None
        if self.handle is not None:
            vk.vkDestroyInstance(self.handle, None)
            self.handle = None

    def __enter__(self) -> "Instance":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
